//! Black-box optimisers shared by stages: [`cmaes`], the (μ/μ_w, λ)-CMA-ES
//! that `gait_tune` searches gait parameters with.

pub mod cmaes;
