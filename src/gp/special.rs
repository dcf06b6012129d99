//! Special functions the likelihoods need: erfc, Φ, log Φ and the inverse
//! Mills ratio N(z)/Φ(z), all accurate for very negative arguments.
//!
//! Rust's standard library has no stable `erf`, and the EP moments
//! (GPML Alg. 3.5, eq. 3.58) divide N(z) by Φ(z), which underflows to 0/0
//! for z below about −38 if computed naively. The rational approximations
//! below are FreeBSD's `s_erf.c` (via musl and the `libm` crate), whose
//! tail form erfc(x) = exp(−x² − 0.5625 + R(1/x²)/S(1/x²))/x lets us take
//! logarithms and ratios analytically, so log Φ(z) and N(z)/Φ(z) stay finite
//! for any finite z.
//!
//! ```text
//! Copyright (C) 1993 by Sun Microsystems, Inc. All rights reserved.
//! Developed at SunPro, a Sun Microsystems, Inc. business.
//! Permission to use, copy, modify, and distribute this
//! software is freely granted, provided that this notice
//! is preserved.
//! ```

#![allow(clippy::excessive_precision, clippy::unreadable_literal)]

const ERX: f64 = 8.45062911510467529297e-01;
const PP0: f64 = 1.28379167095512558561e-01;
const PP1: f64 = -3.25042107247001499370e-01;
const PP2: f64 = -2.84817495755985104766e-02;
const PP3: f64 = -5.77027029648944159157e-03;
const PP4: f64 = -2.37630166566501626084e-05;
const QQ1: f64 = 3.97917223959155352819e-01;
const QQ2: f64 = 6.50222499887672944485e-02;
const QQ3: f64 = 5.08130628187576562776e-03;
const QQ4: f64 = 1.32494738004321644526e-04;
const QQ5: f64 = -3.96022827877536812320e-06;
const PA0: f64 = -2.36211856075265944077e-03;
const PA1: f64 = 4.14856118683748331666e-01;
const PA2: f64 = -3.72207876035701323847e-01;
const PA3: f64 = 3.18346619901161753674e-01;
const PA4: f64 = -1.10894694282396677476e-01;
const PA5: f64 = 3.54783043256182359371e-02;
const PA6: f64 = -2.16637559486879084300e-03;
const QA1: f64 = 1.06420880400844228286e-01;
const QA2: f64 = 5.40397917702171048937e-01;
const QA3: f64 = 7.18286544141962662868e-02;
const QA4: f64 = 1.26171219808761642112e-01;
const QA5: f64 = 1.36370839120290507362e-02;
const QA6: f64 = 1.19844998467991074170e-02;
const RA0: f64 = -9.86494403484714822705e-03;
const RA1: f64 = -6.93858572707181764372e-01;
const RA2: f64 = -1.05586262253232909814e+01;
const RA3: f64 = -6.23753324503260060396e+01;
const RA4: f64 = -1.62396669462573470355e+02;
const RA5: f64 = -1.84605092906711035994e+02;
const RA6: f64 = -8.12874355063065934246e+01;
const RA7: f64 = -9.81432934416914548592e+00;
const SA1: f64 = 1.96512716674392571292e+01;
const SA2: f64 = 1.37657754143519042600e+02;
const SA3: f64 = 4.34565877475229228821e+02;
const SA4: f64 = 6.45387271733267880336e+02;
const SA5: f64 = 4.29008140027567833386e+02;
const SA6: f64 = 1.08635005541779435134e+02;
const SA7: f64 = 6.57024977031928170135e+00;
const SA8: f64 = -6.04244152148580987438e-02;
const RB0: f64 = -9.86494292470009928597e-03;
const RB1: f64 = -7.99283237680523006574e-01;
const RB2: f64 = -1.77579549177547519889e+01;
const RB3: f64 = -1.60636384855821916062e+02;
const RB4: f64 = -6.37566443368389627722e+02;
const RB5: f64 = -1.02509513161107724954e+03;
const RB6: f64 = -4.83519191608651397019e+02;
const SB1: f64 = 3.03380607434824582924e+01;
const SB2: f64 = 3.25792512996573918826e+02;
const SB3: f64 = 1.53672958608443695994e+03;
const SB4: f64 = 3.19985821950859553908e+03;
const SB5: f64 = 2.55305040643316442583e+03;
const SB6: f64 = 4.74528541206955367215e+02;
const SB7: f64 = -2.24409524465858183362e+01;

const LN_2: f64 = std::f64::consts::LN_2;
/// ½ ln(2π).
pub const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

fn high_word(x: f64) -> u32 {
    (x.to_bits() >> 32) as u32
}

/// erfc on [0.84375, 1.25].
fn erfc1(x: f64) -> f64 {
    let s = x.abs() - 1.0;
    let p = PA0 + s * (PA1 + s * (PA2 + s * (PA3 + s * (PA4 + s * (PA5 + s * PA6)))));
    let q = 1.0 + s * (QA1 + s * (QA2 + s * (QA3 + s * (QA4 + s * (QA5 + s * QA6)))));
    1.0 - ERX - p / q
}

/// R/S of the tail form for |x| ≥ 1.25: erfc(x) = exp(−x² − 0.5625 + R/S)/x.
fn tail_rs(x: f64) -> f64 {
    let x = x.abs();
    let s = 1.0 / (x * x);
    if x < 1.0 / 0.35 {
        let r = RA0 + s * (RA1 + s * (RA2 + s * (RA3 + s * (RA4 + s * (RA5 + s * (RA6 + s * RA7))))));
        let q = 1.0 + s * (SA1 + s * (SA2 + s * (SA3 + s * (SA4 + s * (SA5 + s * (SA6 + s * (SA7 + s * SA8)))))));
        r / q
    } else {
        let r = RB0 + s * (RB1 + s * (RB2 + s * (RB3 + s * (RB4 + s * (RB5 + s * RB6)))));
        let q = 1.0 + s * (SB1 + s * (SB2 + s * (SB3 + s * (SB4 + s * (SB5 + s * (SB6 + s * SB7))))));
        r / q
    }
}

/// erfc(x) for x ≥ 0.84375 (FreeBSD's split of −x² keeps full precision).
fn erfc_pos(x: f64) -> f64 {
    if x < 1.25 {
        return erfc1(x);
    }
    if x >= 28.0 {
        return 0.0;
    }
    let z = f64::from_bits(x.to_bits() & 0xffff_ffff_0000_0000);
    (-z * z - 0.5625).exp() * ((z - x) * (z + x) + tail_rs(x)).exp() / x
}

/// The complementary error function, accurate to about one ulp.
pub fn erfc(x: f64) -> f64 {
    if x.is_nan() {
        return f64::NAN;
    }
    let ax = x.abs();
    if high_word(ax) < 0x3feb_0000 {
        // |x| < 0.84375
        if ax < 1.0e-17 {
            return 1.0 - x;
        }
        let z = x * x;
        let r = PP0 + z * (PP1 + z * (PP2 + z * (PP3 + z * PP4)));
        let s = 1.0 + z * (QQ1 + z * (QQ2 + z * (QQ3 + z * (QQ4 + z * QQ5))));
        let y = r / s;
        if x < 0.25 {
            return 1.0 - (x + x * y);
        }
        return 0.5 - (x - 0.5 + x * y);
    }
    if x > 0.0 {
        erfc_pos(x)
    } else {
        2.0 - erfc_pos(ax)
    }
}

/// Standard normal density N(z).
pub fn norm_pdf(z: f64) -> f64 {
    (-0.5 * z * z - HALF_LN_2PI).exp()
}

/// Standard normal distribution function Φ(z) = ½ erfc(−z/√2).
pub fn norm_cdf(z: f64) -> f64 {
    0.5 * erfc(-z * std::f64::consts::FRAC_1_SQRT_2)
}

/// Threshold below which Φ is taken through the tail form (x = −z/√2 ≥ 1.25).
const TAIL_Z: f64 = -1.25 * std::f64::consts::SQRT_2;

/// log Φ(z), finite for every finite z.
pub fn log_norm_cdf(z: f64) -> f64 {
    if z < TAIL_Z {
        let x = -z * std::f64::consts::FRAC_1_SQRT_2;
        -LN_2 - x * x - 0.5625 + tail_rs(x) - x.ln()
    } else if z > 0.0 {
        (-0.5 * erfc(z * std::f64::consts::FRAC_1_SQRT_2)).ln_1p()
    } else {
        norm_cdf(z).ln()
    }
}

/// The inverse Mills ratio N(z)/Φ(z), finite for every finite z
/// (≈ −z for very negative z).
pub fn norm_pdf_over_cdf(z: f64) -> f64 {
    if z < TAIL_Z {
        // N(z)/Φ(z) = √(2/π)·x·exp(0.5625 − R/S), x = −z/√2: the x² terms cancel exactly.
        let x = -z * std::f64::consts::FRAC_1_SQRT_2;
        (2.0 / std::f64::consts::PI).sqrt() * x * (0.5625 - tail_rs(x)).exp()
    } else {
        norm_pdf(z) / norm_cdf(z)
    }
}

/// log(1 + eˣ) without overflow.
pub fn log1p_exp(x: f64) -> f64 {
    if x > 0.0 {
        x + (-x).exp().ln_1p()
    } else {
        x.exp().ln_1p()
    }
}

/// The logistic function σ(x) = 1/(1 + e⁻ˣ), stable for both signs.
pub fn sigmoid(x: f64) -> f64 {
    if x >= 0.0 {
        1.0 / (1.0 + (-x).exp())
    } else {
        let e = x.exp();
        e / (1.0 + e)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erfc_known_values() {
        // Values from Abramowitz & Stegun / mpmath, 16 digits.
        let cases = [
            (0.0, 1.0),
            (0.5, 0.4795001221869535),
            (1.0, 0.15729920705028513),
            (2.0, 0.004677734981047266),
            (3.0, 2.209049699858544e-05),
            (5.0, 1.5374597944280349e-12),
            (-1.0, 1.8427007929497148),
        ];
        for (x, want) in cases {
            let got = erfc(x);
            assert!(((got - want) / want).abs() < 1e-14, "erfc({x}) = {got}, want {want}");
        }
    }

    #[test]
    fn log_cdf_matches_direct_where_both_work_and_stays_finite_far_out() {
        for i in 0..200 {
            let z = -30.0 + 0.3 * i as f64;
            let direct = norm_cdf(z).ln();
            let got = log_norm_cdf(z);
            assert!((got - direct).abs() < 1e-12 * direct.abs().max(1.0), "z = {z}: {got} vs {direct}");
        }
        // Asymptotic: log Φ(z) = −z²/2 − log(−z) − ½ log 2π + log(1 − 1/z² + 3/z⁴ − …)
        // ≈ … − 1/z² + 5/(2z⁴) for z → −∞.
        for z in [-50.0, -1e3, -1e6] {
            let want = -0.5 * z * z - (-z as f64).ln() - HALF_LN_2PI - 1.0 / (z * z) + 2.5 / z.powi(4);
            let got = log_norm_cdf(z);
            assert!(got.is_finite());
            assert!(((got - want) / want).abs() < 1e-12, "z = {z}: {got} vs {want}");
        }
        assert!((log_norm_cdf(40.0)).abs() < 1e-300);
    }

    #[test]
    fn mills_ratio_continuous_and_asymptotic() {
        for i in 0..400 {
            let z = -20.0 + 0.1 * i as f64;
            let direct = norm_pdf(z) / norm_cdf(z);
            let got = norm_pdf_over_cdf(z);
            assert!(((got - direct) / direct).abs() < 1e-12, "z = {z}: {got} vs {direct}");
        }
        // N/Φ ≈ −z − 1/z + 2/z³ for z → −∞.
        for z in [-100.0f64, -1e4, -1e8] {
            let want = -z - 1.0 / z + 2.0 / z.powi(3);
            let got = norm_pdf_over_cdf(z);
            assert!(((got - want) / want).abs() < 1e-10, "z = {z}: {got} vs {want}");
        }
    }

    #[test]
    fn logistic_helpers() {
        assert_eq!(sigmoid(0.0), 0.5);
        assert!((sigmoid(800.0) - 1.0).abs() < 1e-300 && sigmoid(-800.0) >= 0.0);
        assert!((log1p_exp(800.0) - 800.0).abs() < 1e-12);
        assert!((log1p_exp(-1.0) - (1.0 + (-1.0f64).exp()).ln()).abs() < 1e-15);
    }
}
