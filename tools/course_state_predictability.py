"""Dev-only cross-check (not part of the product or CI): can any off-the-shelf
classifier predict, from the 19 features of a queried course state, whether
each controller succeeds? Trains gradient-boosted trees and logistic
regression on the states of training courses 0-49 of `course_states` and
scores them on courses 50+, beside the majority class and the pipeline's own
GP probabilities (`meta_p_*`, grid-trained). Also: the one-stair success of
choosing the most probable controller by the boosted trees, against the best
single controller and perfect choices.

    python3 tools/course_state_predictability.py [datasets/course_states/data.parquet]

Needs pyarrow, numpy, scikit-learn.
"""
import sys

import numpy as np
import pyarrow.parquet as pq
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.linear_model import LogisticRegression
from sklearn.preprocessing import StandardScaler

path = sys.argv[1] if len(sys.argv) > 1 else "datasets/course_states/data.parquet"
t = pq.read_table(path).to_pydict()
features = [k for k in t if not k.startswith(("meta", "success", "outcome"))]
controllers = [k[len("success_"):] for k in t if k.startswith("success_")]
X = np.array([t[f] for f in features]).T
course = np.array(t["meta_course"])
train, test = course < 50, course >= 50
print(f"{len(features)} features; {train.sum()} training states (courses 0-49), {test.sum()} test states")
prob = {}
for c in controllers:
    y = np.array(t["success_" + c]).astype(int)
    majority = max(y[test].mean(), 1 - y[test].mean())
    boosted = HistGradientBoostingClassifier(max_iter=300, learning_rate=0.05, random_state=0).fit(X[train], y[train])
    scale = StandardScaler().fit(X[train])
    logistic = LogisticRegression(max_iter=2000).fit(scale.transform(X[train]), y[train])
    gp = ((np.array(t["meta_p_" + c])[test] > 0.5) == y[test]).mean()
    prob[c] = boosted.predict_proba(X[test])[:, 1]
    print(
        f"{c:10s} majority {majority:.3f}  boosted trees {boosted.score(X[test], y[test]):.3f}  "
        f"logistic {logistic.score(scale.transform(X[test]), y[test]):.3f}  GP (grid-trained) {gp:.3f}"
    )
S = np.array([t["success_" + c] for c in controllers]).astype(float).T[test]
choice = np.array([prob[c] for c in controllers]).T.argmax(1)
best = S.mean(0).argmax()
print(
    f"test states: best single controller ({controllers[best]}) {S[:, best].mean():.3f}, "
    f"boosted trees' most probable {S[np.arange(len(S)), choice].mean():.3f}, some controller {S.max(1).mean():.3f}"
)
