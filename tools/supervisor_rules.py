"""Dev-only cross-check (not part of the product or CI): could a better
decision rule over the pipeline's own classifier probabilities beat the best
single controller on the states the supervisor queries? Reads `course_states`
(every queried state labelled for every controller by simulation, with the
grid-trained EP classifiers' probabilities `meta_p_*`) and the training
courses of `split_course`, fits each rule on the training courses and scores
its one-stair success on the held-out courses:

- each controller alone, and perfect choices (an upper bound);
- `most_probable` (the pipeline's rule);
- Platt-calibrated most probable (a logistic map of each classifier's logit,
  fitted on the training courses);
- per-controller logit offsets (grid −4..4 in steps of 0.5, the last
  controller's offset 0) that maximise one-stair success on the training
  courses.

    python3 tools/supervisor_rules.py [datasets/course_states/data.parquet [datasets/split_course/train.parquet]]

Needs pyarrow, numpy, scikit-learn.
"""
import itertools
import sys

import numpy as np
import pyarrow.parquet as pq
from sklearn.linear_model import LogisticRegression

states = sys.argv[1] if len(sys.argv) > 1 else "datasets/course_states/data.parquet"
train_table = sys.argv[2] if len(sys.argv) > 2 else "datasets/split_course/train.parquet"
t = pq.read_table(states).to_pydict()
controllers = [k[len("success_"):] for k in t if k.startswith("success_")]
S = np.array([[float(v) for v in t["success_" + c]] for c in controllers]).T
P = np.clip(np.array([t["meta_p_" + c] for c in controllers]).T, 1e-6, 1 - 1e-6)
logit = np.log(P / (1 - P))
train_courses = set(pq.read_table(train_table).to_pydict()["meta_course"])
train = np.array([c in train_courses for c in t["meta_course"]])
test = ~train


def success(choice, rows):
    return S[rows][np.arange(rows.sum()), choice[rows]].mean()


print(f"controllers {controllers}; {train.sum()} training states, {test.sum()} held-out states")
for name, rows in [("training courses", train), ("held-out courses", test)]:
    alone = ", ".join(f"{c} {v:.4f}" for c, v in zip(controllers, S[rows].mean(0)))
    print(f"{name}: perfect choices {S[rows].max(1).mean():.4f}; alone: {alone}")
print(f"most_probable: held-out {success(P.argmax(1), test):.4f}")
calibrated = np.zeros_like(logit)
for j in range(len(controllers)):
    fit = LogisticRegression(C=1e6).fit(logit[train, j : j + 1], S[train, j])
    calibrated[:, j] = fit.decision_function(logit[:, j : j + 1])
print(f"Platt-calibrated most probable: held-out {success(calibrated.argmax(1), test):.4f}")
grid = np.arange(-4.0, 4.01, 0.5)
best = None
for offsets in itertools.product(grid, repeat=len(controllers) - 1):
    off = np.array(list(offsets) + [0.0])
    v = success((logit + off).argmax(1), train)
    if best is None or v > best[0]:
        best = (v, off)
choice = (logit + best[1]).argmax(1)
counts = np.bincount(choice[test], minlength=len(controllers))
print(
    f"offsets {best[1].tolist()} (training {best[0]:.4f}): held-out {success(choice, test):.4f}; "
    f"held-out choices {dict(zip(controllers, counts.tolist()))}"
)
