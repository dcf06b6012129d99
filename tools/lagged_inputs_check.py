"""Dev-only check (not used by the product or CI): are the stepping transitions Markov in
(roll, phase, u)? Grouped 5-fold CV error of a GP of next_roll with and without lagged inputs,
on a tune_learning workspace: python3 tools/lagged_inputs_check.py SEED FAMILY (e.g. 100 step_e3kb4).
Also prints local least-squares slopes of next_roll near the mean state and action.
Needs pandas, pyarrow, scikit-learn."""
import pandas as pd, numpy as np, sys, warnings
warnings.filterwarnings('ignore')
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, WhiteKernel, ConstantKernel as C
from sklearn.model_selection import cross_val_score, GroupKFold
seed=sys.argv[1]; fam=sys.argv[2]
fs=[f'datasets/step_data1@{seed}/transitions.parquet']+[f'datasets/{fam}_data{i}@{seed}/transitions.parquet' for i in (2,3)]
ds=[]
for j,f in enumerate(fs):
    d=pd.read_parquet(f); d['ep']=j*100+d.meta_rollout
    g=d.groupby('ep')
    for c in ['roll_rad','phase_rad','u_rad']:
        d['prev_'+c]=g[c].shift(1)
    ds.append(d)
d=pd.concat(ds).dropna()
d=d[d.meta_k>=1]
y=d.next_roll_rad.values
for feats in [['roll_rad','phase_rad','u_rad'],['roll_rad','phase_rad','u_rad','prev_roll_rad','prev_u_rad'],['roll_rad','phase_rad','u_rad','prev_roll_rad','prev_phase_rad','prev_u_rad']]:
    X=d[feats].values; X=(X-X.mean(0))/X.std(0)
    gp=GaussianProcessRegressor(C(1.0)*RBF([1.0]*len(feats),length_scale_bounds=(0.05,100))+WhiteKernel(1e-2),normalize_y=True)
    s=cross_val_score(gp,X,y,cv=GroupKFold(5),groups=d.ep.values,scoring='neg_mean_squared_error')
    gp.fit(X,y)
    print(len(feats),'features: CV rmse %.5f'%np.sqrt(-s.mean()),'rows',len(y), gp.kernel_)

# Local least-squares slopes of next_roll near the data's mean state and action (the README
# compares them with the GP's slopes printed by tests/model_policy_ranking.rs).
u0, r0 = d.u_rad.mean(), d.roll_rad.mean()
for w in [0.01, 0.02, 0.04]:
    m = d[(abs(d.u_rad - u0) < w) & (abs(d.roll_rad - r0) < 0.04)]
    A = np.c_[m.roll_rad, m.phase_rad, m.u_rad, np.ones(len(m))]
    c = np.linalg.lstsq(A, m.next_roll_rad.values, rcond=None)[0]
    print(f'local fit |u - {u0:.4f}| < {w}: rows {len(m)}, d/droll {c[0]:.3f}, d/dphase {c[1]:.3f}, d/du {c[2]:.3f}')
