//! The fast DCT path against the naive sum, Parseval and the basis' orthonormality.
#![allow(clippy::unwrap_used)]

mod common;

use common::Rng;
use msk_core::dct::{dct2_matrix, dct2_naive, first_high, high_ratio_naive};
use msk_core::{high_ratio, Signal};
use nalgebra::DMatrix;

#[test]
fn basis_is_orthonormal() {
    for w in 2..=64 {
        let b = dct2_matrix(w);
        let err = (&b * b.transpose() - DMatrix::identity(w, w)).abs().max();
        assert!(err < 1e-12, "W = {w}: |B B^T - I| = {err}");
    }
}

#[test]
fn naive_matches_scipy_values() {
    // scipy.fft.dct([1, 2, 3, 4], type=2, norm="ortho")
    let x = DMatrix::from_column_slice(4, 1, &[1.0, 2.0, 3.0, 4.0]);
    let c = dct2_naive(&x);
    let want = [
        5.0,
        -2.230_442_497_387_663_5,
        0.0,
        -0.158_512_667_781_107_06,
    ];
    for (k, w) in want.iter().enumerate() {
        assert!(
            (c[(k, 0)] - w).abs() < 1e-12,
            "k = {k}: {} != {w}",
            c[(k, 0)]
        );
    }
}

#[test]
fn parseval_holds_for_random_windows() {
    let mut rng = Rng::new(1);
    for w in 2..=64 {
        let x = DMatrix::from_vec(w, 3, rng.vec(w * 3));
        let c = dct2_naive(&x);
        let lhs = c.norm_squared();
        let rhs = x.norm_squared();
        assert!((lhs - rhs).abs() <= 1e-12 * rhs, "W = {w}: {lhs} != {rhs}");
    }
}

#[test]
fn matrix_product_equals_naive_sum() {
    let mut rng = Rng::new(2);
    for w in 2..=64 {
        let x = DMatrix::from_vec(w, 2, rng.vec(w * 2));
        let err = (dct2_matrix(w) * &x - dct2_naive(&x)).abs().max();
        assert!(err < 1e-12, "W = {w}: {err}");
    }
}

#[test]
fn first_high_is_ceil_half() {
    assert_eq!(first_high(2), 1);
    assert_eq!(first_high(15), 8);
    assert_eq!(first_high(16), 8);
}

fn check_fast_against_naive(t: usize, d: usize, w: usize, rng: &mut Rng) {
    let a = rng.walk(t, d);
    let sig = Signal::new("actions", &a[..], t, d).unwrap();
    let fast = high_ratio(&sig, w).unwrap();
    // Velocities, T x d, for the naive path.
    let vel = DMatrix::from_fn(t, d, |i, c| {
        if i == 0 {
            0.0
        } else {
            a[i * d + c] - a[(i - 1) * d + c]
        }
    });
    let naive = high_ratio_naive(&vel, w);
    assert_eq!(fast.len(), naive.len());
    for (i, (f, n)) in fast.iter().zip(&naive).enumerate() {
        assert!(
            (f - n).abs() <= 1e-12 + 1e-9 * n.abs(),
            "T = {t}, d = {d}, W = {w}, t = {i}: fast {f} != naive {n}"
        );
    }
}

#[test]
fn fast_ratio_matches_naive_for_every_window_2_to_64() {
    let mut rng = Rng::new(3);
    for w in 2..=64 {
        check_fast_against_naive(97, 3, w, &mut rng);
    }
}

#[test]
fn general_kernel_over_episodes_longer_than_its_block() {
    // W = 9 and 17 take the general loop, which runs in blocks of 1024 frames; 20, 24, 33
    // and 100 the matrix products, in blocks of 1024 frames too.
    let mut rng = Rng::new(6);
    let cases = [
        (1024, 17),
        (1025, 17),
        (3000, 9),
        (1025, 20),
        (2500, 24),
        (2049, 33),
        (2100, 100),
    ];
    for (t, w) in cases {
        check_fast_against_naive(t, 2, w, &mut rng);
    }
}

/// The unfolded path (windows past the table) against the naive sum, on windows short
/// enough for the naive one, longer and shorter than the episode.
#[test]
fn unfolded_path_matches_naive() {
    use msk_core::dct::{high_ratio_from_velocity, HighBasis, Scratch};
    let mut rng = Rng::new(7);
    let mut s = Scratch::default();
    for (t, d, w) in [
        (1, 2, 16),
        (2, 2, 16),
        (3, 1, 5),
        (5, 3, 16),
        (12, 2, 2),
        (12, 2, 3),
        (16, 2, 16),
        (17, 2, 33),
        (40, 3, 16),
        (40, 3, 64),
        (30, 2, 61),
        (97, 2, 8),
    ] {
        let a = rng.walk(t, d);
        let vel = DMatrix::from_fn(t, d, |i, c| {
            if i == 0 {
                0.0
            } else {
                a[i * d + c] - a[(i - 1) * d + c]
            }
        });
        let cols: Vec<f64> = (0..d)
            .flat_map(|c| vel.column(c).iter().copied().collect::<Vec<_>>())
            .collect();
        let mut got = vec![0.0; t];
        high_ratio_from_velocity(&HighBasis::unfolded(w), &cols, t, &mut got, &mut s);
        let want = high_ratio_naive(&vel, w);
        for (i, (g, n)) in got.iter().zip(&want).enumerate() {
            assert!(
                (g - n).abs() <= 1e-12 + 1e-9 * n.abs(),
                "T = {t}, W = {w}, t = {i}: unfolded {g} != naive {n}"
            );
        }
    }
}

/// The unfolded path's matrix products in many blocks of frames and of k (a budget of a few
/// values per matrix) give the energies of one block each.
#[test]
fn unfolded_path_in_small_blocks_matches_one_block() {
    use msk_core::dct::{energies_unfolded_in, Scratch};
    let mut rng = Rng::new(11);
    let mut s = Scratch::default();
    for (t, d, w) in [
        (1, 1, 6),
        (2, 2, 5),
        (3, 1, 9),
        (50, 2, 16),
        (200, 3, 61),
        (90, 2, 300),
    ] {
        let cols = rng.walk(t, d);
        let run = |budget: usize, s: &mut Scratch| {
            let (mut high, mut total) = (vec![0.0; t], vec![0.0; t]);
            energies_unfolded_in(w, &cols, t, &mut high, &mut total, s, budget);
            (high, total)
        };
        let (want_high, want_total) = run(usize::MAX / 4, &mut s);
        for budget in [1, 40, 700] {
            let (high, total) = run(budget, &mut s);
            assert_eq!(total, want_total);
            for (i, (g, n)) in high.iter().zip(&want_high).enumerate() {
                assert!(
                    (g - n).abs() <= 1e-12 * (1.0 + n.abs()),
                    "T = {t}, W = {w}, budget {budget}, t = {i}: {g} != {n}"
                );
            }
        }
    }
}

#[test]
fn fast_ratio_matches_naive_when_episode_is_shorter_than_window() {
    let mut rng = Rng::new(4);
    for (t, w) in [
        (1, 16),
        (2, 16),
        (5, 16),
        (7, 8),
        (15, 16),
        (16, 16),
        (3, 33),
    ] {
        check_fast_against_naive(t, 2, w, &mut rng);
    }
}

#[test]
fn fast_ratio_f32_input_is_read_as_f64() {
    let mut rng = Rng::new(5);
    let a64 = rng.walk(50, 2);
    let a32: Vec<f32> = a64.iter().map(|&x| x as f32).collect();
    let widened: Vec<f64> = a32.iter().map(|&x| f64::from(x)).collect();
    let r32 = high_ratio(&Signal::new("actions", &a32[..], 50, 2).unwrap(), 16).unwrap();
    let r64 = high_ratio(&Signal::new("actions", &widened[..], 50, 2).unwrap(), 16).unwrap();
    assert_eq!(r32, r64);
}

#[test]
fn constant_velocity_gives_exactly_zero() {
    let a: Vec<f64> = (0..80).map(|t| 0.37 * f64::from(t) - 5.0).collect();
    let r = high_ratio(&Signal::new("actions", &a[..], 80, 1).unwrap(), 16).unwrap();
    // Frame 0 has v = 0 and its clamped windows mix it in; away from the head, every
    // window holds one constant velocity.
    assert!(r[9..].iter().all(|&x| x == 0.0), "{r:?}");
}

#[test]
fn constant_velocity_gives_exactly_zero_through_the_matrix_products() {
    let a: Vec<f64> = (0..300).map(|t| 0.37 * f64::from(t) - 5.0).collect();
    for w in [41, 48, 130] {
        let r = high_ratio(&Signal::new("actions", &a[..], 300, 1).unwrap(), w).unwrap();
        assert!(r[w..].iter().all(|&x| x == 0.0), "W = {w}: {r:?}");
    }
}

#[test]
fn still_actions_give_zero_ratio() {
    let a = vec![1.5; 40];
    let r = high_ratio(&Signal::new("actions", &a[..], 20, 2).unwrap(), 16).unwrap();
    assert!(r.iter().all(|&x| x == 0.0));
}

#[test]
fn fixed_window_kernels_match_naive_for_every_short_length() {
    // W = 8 and 16 run register blocks of 8 and 4 frames and a last loop of single frames:
    // every length up to 40 meets each of them, and their ends; the velocities are taken
    // in blocks of 8 frames for up to 8 columns, by a plain loop past that.
    let mut rng = Rng::new(11);
    for w in [8, 16] {
        for t in 1..=40 {
            for d in [1, 2, 7, 8, 9] {
                check_fast_against_naive(t, d, w, &mut rng);
            }
        }
    }
}
