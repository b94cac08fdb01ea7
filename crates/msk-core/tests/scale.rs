//! Every quantity of the labels is scale-free: a signal times a power of two gets the same
//! labels, even far outside the range where its squares are normal numbers.
#![allow(clippy::unwrap_used)] // tests: a failure should stop them loudly

mod common;

use common::Rng;
use msk_core::{annotate, bend, high_ratio, Episode, EpisodeLabels, Labeler, Params, Signal};

const T: usize = 240;

fn scaled(x: &[f64], factor: f64) -> Vec<f64> {
    x.iter().map(|v| v * factor).collect()
}

/// 2^k for k in [-1074, 1023].
fn pow2(k: i32) -> f64 {
    if k < -1022 {
        pow2(k + 64) / 18_446_744_073_709_551_616.0
    } else {
        f64::from_bits(((k + 1023) as u64) << 52)
    }
}

fn label(a: &[f64], p: &[f64], g: &[f64], params: &Params) -> EpisodeLabels {
    let ep = Episode {
        positions: Some(Signal::new("positions", p, T, 3).unwrap()),
        gripper: Some(Signal::new("gripper", g, T, 1).unwrap()),
        ..Episode::new(Signal::new("actions", a, T, 4).unwrap())
    };
    annotate(&ep, params).unwrap()
}

/// Random walks of whole numbers below 2^13: times any power of two down to 2^-1060, even
/// into the subnormals, they are exact, so the scaled signal is the same signal.
fn inputs() -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut rng = Rng::new(17);
    let whole = |x: Vec<f64>| x.iter().map(|v| (v * 4000.0).round()).collect::<Vec<f64>>();
    let a = whole(rng.walk(T, 4));
    let p = whole(rng.walk(T, 3));
    let g: Vec<f64> = (0..T).map(|t| f64::from(u8::from(t > T / 2))).collect();
    (a, p, g)
}

#[test]
fn powers_of_two_far_out_of_range_give_the_same_labels() {
    let (a, p, g) = inputs();
    for labeler in [
        Labeler::Msk,
        Labeler::Keyframes,
        Labeler::Velocity,
        Labeler::LowVelocity,
    ] {
        let params = Params {
            labeler,
            ..Params::default()
        };
        let want = label(&a, &p, &g, &params);
        assert!(want.ratio.iter().any(|&r| r > 0.0) || labeler != Labeler::Msk);
        for k in [-1060, -1000, -700, -450, -401, 401, 450, 700, 1000] {
            let f = pow2(k);
            let got = label(&scaled(&a, f), &scaled(&p, f), &g, &params);
            assert_eq!(got.threshold.to_bits(), want.threshold.to_bits());
            let nan = |l: EpisodeLabels| EpisodeLabels {
                threshold: 0.0,
                ..l
            };
            assert_eq!(nan(got), nan(want.clone()), "{labeler:?} at 2^{k}");
        }
    }
}

#[test]
fn a_scale_that_is_no_power_of_two_changes_only_the_last_bits() {
    let (a, p, g) = inputs();
    let params = Params::default();
    let want = label(&a, &p, &g, &params);
    for f in [1e-170, 1e-300, 1e160, 1e300] {
        let got = label(&scaled(&a, f), &scaled(&p, f), &g, &params);
        for (name, x, y) in [
            ("ratio", &got.ratio, &want.ratio),
            ("bend", &got.bend, &want.bend),
        ] {
            for (t, (u, v)) in x.iter().zip(y.iter()).enumerate() {
                assert!(
                    (u - v).abs() <= 1e-9 * v.abs().max(1e-300),
                    "{name}[{t}] at {f:e}"
                );
            }
        }
        assert_eq!(got.key, want.key, "key at {f:e}");
        assert_eq!(got.t_star, want.t_star, "t_star at {f:e}");
    }
}

#[test]
fn the_step_functions_scale_too() {
    let (a, p, _) = inputs();
    let r = high_ratio(&Signal::new("a", &a[..], T, 4).unwrap(), 16).unwrap();
    let b = bend(&Signal::new("p", &p[..], T, 3).unwrap(), 16).unwrap();
    assert!(r.iter().any(|&x| x > 0.0) && b.iter().any(|&x| x > 0.0));
    for k in [-1060, -600, 600, 1000] {
        let (fa, fp) = (scaled(&a, pow2(k)), scaled(&p, pow2(k)));
        let fa = Signal::new("a", &fa[..], T, 4).unwrap();
        let fp = Signal::new("p", &fp[..], T, 3).unwrap();
        assert_eq!(high_ratio(&fa, 16).unwrap(), r, "high_ratio at 2^{k}");
        assert_eq!(bend(&fp, 16).unwrap(), b, "bend at 2^{k}");
    }
}

#[test]
fn samples_near_the_largest_finite_value_do_not_overflow() {
    // Alternating +-1e300: the velocities alone (2e300) are past f64::MAX / 1e8.
    let x: Vec<f64> = (0..64)
        .map(|t| if t % 2 == 0 { 1e300 } else { -1e300 })
        .collect();
    let r = high_ratio(&Signal::new("a", &x[..], 64, 1).unwrap(), 16).unwrap();
    let unit: Vec<f64> = x.iter().map(|v| v / 1e300).collect();
    let want = high_ratio(&Signal::new("a", &unit[..], 64, 1).unwrap(), 16).unwrap();
    assert!(want[32] > 0.9, "{}", want[32]);
    for (t, (u, v)) in r.iter().zip(&want).enumerate() {
        assert!((u - v).abs() <= 1e-12, "r[{t}] = {u}, want {v}");
    }
    let huge = vec![f64::MAX; 40];
    let flat = high_ratio(&Signal::new("a", &huge[..], 40, 1).unwrap(), 16).unwrap();
    assert!(flat.iter().all(|&v| v == 0.0));
}

#[test]
fn f32_and_in_range_signals_are_labeled_as_given() {
    // The largest f32 squares to about 1e77: never scaled, and nothing to scale.
    let x: Vec<f32> = (0..T).map(|t| ((t * 7919) % 13) as f32 * 1e37).collect();
    let as_f64: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
    let a = high_ratio(&Signal::new("a", &x[..], T, 1).unwrap(), 16).unwrap();
    let b = high_ratio(&Signal::new("a", &as_f64[..], T, 1).unwrap(), 16).unwrap();
    assert_eq!(a, b);
    assert!(a.iter().any(|&v| v > 0.0));
}
