//! Each step of the pipeline on hand-made cases.

mod common;

use msk_core::keyframes::{gripper_changes, stop_entries};
use msk_core::segments::{
    dense_t_star, dilate_into, drop_short_runs, next_key_start, segments, t_star,
};
use msk_core::signals::{speeds, velocities};
use msk_core::stats::{median, quantile};
use msk_core::{annotate, bend, relabel_chunks, Episode, Labeler, Params, Signal};

fn mask(s: &str) -> Vec<bool> {
    s.chars().map(|c| c == '1').collect()
}

fn show(m: &[bool]) -> String {
    m.iter().map(|&b| if b { '1' } else { '0' }).collect()
}

#[test]
fn velocities_start_at_zero() {
    let a = [1.0, 10.0, 3.0, 12.0, 6.0, 15.0];
    let mut v = Vec::new();
    velocities(&Signal::new("a", &a[..], 3, 2).unwrap(), &mut v);
    // Column-major: column 0 then column 1.
    assert_eq!(v, vec![0.0, 2.0, 3.0, 0.0, 2.0, 3.0]);
}

#[test]
fn speeds_are_row_norms() {
    let diffs = [0.0, 3.0, 0.0, 0.0, 4.0, 1.0];
    let mut s = Vec::new();
    speeds(&diffs, 3, &mut s);
    assert_eq!(s, vec![0.0, 5.0, 1.0]);
}

#[test]
fn quantile_is_numpy_linear() {
    let mut buf = Vec::new();
    // numpy.quantile([4, 1, 3, 2], 0.75) == 3.25, 0.5 -> 2.5, 0 -> 1, 1 -> 4
    assert_eq!(quantile(&[4.0, 1.0, 3.0, 2.0], 0.75, &mut buf), 3.25);
    assert_eq!(quantile(&[4.0, 1.0, 3.0, 2.0], 0.5, &mut buf), 2.5);
    assert_eq!(quantile(&[4.0, 1.0, 3.0, 2.0], 0.0, &mut buf), 1.0);
    assert_eq!(quantile(&[4.0, 1.0, 3.0, 2.0], 1.0, &mut buf), 4.0);
    assert_eq!(quantile(&[7.0], 0.3, &mut buf), 7.0);
    assert!(quantile(&[], 0.3, &mut buf).is_nan());
}

#[test]
fn median_takes_mean_of_middle_pair() {
    let mut buf = Vec::new();
    assert_eq!(median(&[5.0, 1.0, 3.0], &mut buf), 3.0);
    assert_eq!(median(&[5.0, 1.0, 3.0, 2.0], &mut buf), 2.5);
    assert!(median(&[], &mut buf).is_nan());
}

#[test]
fn short_runs_are_dropped() {
    let mut m = mask("1101110111100");
    drop_short_runs(&mut m, 3);
    assert_eq!(show(&m), "0001110111100");
    let mut m = mask("1101");
    drop_short_runs(&mut m, 0);
    assert_eq!(show(&m), "1101");
}

#[test]
fn dilation_widens_each_side_and_clamps() {
    let mut out = vec![false; 10];
    dilate_into(&mask("1000000100"), 2, &mut out);
    assert_eq!(show(&out), "1110011111");
    let mut out = mask("0000000001");
    dilate_into(&mask("0000100000"), 0, &mut out);
    assert_eq!(show(&out), "0000100001");
}

#[test]
fn dilation_matches_its_definition_for_any_radius() {
    // Each frame within `radius` of a positive, ORed into what `out` held; the O(T) sweep
    // against the definition, radii past T included (which once cost O(T x positives)).
    let mut rng = common::Rng::new(21);
    for t_len in 0..40 {
        for radius in [0, 1, 2, 3, 7, 39, 40, 1000, usize::MAX] {
            let m: Vec<bool> = (0..t_len).map(|_| rng.uniform() > 0.6).collect();
            let before: Vec<bool> = (0..t_len).map(|_| rng.uniform() > 0.8).collect();
            let want: Vec<bool> = (0..t_len)
                .map(|t| before[t] || (0..t_len).any(|s| m[s] && s.abs_diff(t) <= radius))
                .collect();
            let mut out = before.clone();
            dilate_into(&m, radius, &mut out);
            assert_eq!(out, want, "T = {t_len}, radius {radius}, mask {}", show(&m));
        }
    }
}

#[test]
fn segments_and_skip_targets() {
    let key = mask("0011000111");
    let segs = segments(&key);
    assert_eq!(segs, vec![[2, 3], [7, 9]]);
    let nks = next_key_start(&segs, key.len());
    assert_eq!(nks, vec![2, 2, 7, 7, 7, 7, 7, -1, -1, -1]);
    let ts = t_star(&key, &nks);
    assert_eq!(ts, vec![2, 2, 3, 4, 7, 7, 7, 8, 9, 10]);
    assert_eq!(dense_t_star(3), vec![1, 2, 3]);
}

#[test]
fn no_segments_means_dense_targets() {
    let key = vec![false; 4];
    let nks = next_key_start(&segments(&key), 4);
    assert_eq!(nks, vec![-1; 4]);
    assert_eq!(t_star(&key, &nks), vec![1, 2, 3, 4]);
}

#[test]
fn gripper_changes_at_midpoint_crossings() {
    // Column 0 closes at t = 2 and opens at t = 4; column 1 never moves.
    let g = [0.0, 5.0, 0.1, 5.0, 1.0, 5.0, 1.0, 5.0, 0.0, 5.0];
    let mut kf = vec![false; 5];
    gripper_changes(
        &Signal::new("g", &g[..], 5, 2).unwrap(),
        &mut kf,
        &mut Vec::new(),
    );
    assert_eq!(show(&kf), "00101");
}

#[test]
fn stop_entries_after_motion() {
    // speed[0] is ignored; the median of speed[1:] is 1, so slow means <= 0.1.
    let speed = [0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.05, 1.0];
    let mut kf = vec![false; speed.len()];
    stop_entries(&speed, 0.1, &mut kf, &mut Vec::new());
    assert_eq!(show(&kf), "00010010");
}

#[test]
fn stop_entries_need_three_frames() {
    let mut kf = vec![false; 2];
    stop_entries(&[0.0, 0.0], 0.1, &mut kf, &mut Vec::new());
    assert_eq!(show(&kf), "00");
}

#[test]
fn bend_is_zero_on_a_straight_line_and_positive_on_a_corner() {
    let line: Vec<f64> = (0..40)
        .flat_map(|t| [f64::from(t), 2.0 * f64::from(t), 0.0])
        .collect();
    let b = bend(&Signal::new("p", &line[..], 40, 3).unwrap(), 8).unwrap();
    // Away from the clamped edges the window moves at constant speed along its chord; at the
    // edges, repeated frames lag behind the uniformly spaced chord points.
    assert!(b[4..37].iter().all(|&x| x.abs() < 1e-12), "{b:?}");
    assert!(b[0] > 1.0 && b[39] > 1.0, "{b:?}");
    let corner: Vec<f64> = (0..40)
        .flat_map(|t| {
            let t = f64::from(t);
            if t < 20.0 {
                [t, 0.0, 0.0]
            } else {
                [20.0, t - 20.0, 0.0]
            }
        })
        .collect();
    let b = bend(&Signal::new("p", &corner[..], 40, 3).unwrap(), 8).unwrap();
    assert!(b[20] > 0.3, "{}", b[20]);
    assert!(b[5].abs() < 1e-12);
}

#[test]
fn still_positions_bend_zero() {
    let p = vec![0.5; 30];
    let b = bend(&Signal::new("p", &p[..], 10, 3).unwrap(), 16).unwrap();
    assert_eq!(b, vec![0.0; 10]);
}

fn walk(t: usize) -> Vec<f64> {
    (0..t)
        .map(|i| ((i as f64) * 0.2).sin() + ((i * i) % 7) as f64 * 0.01)
        .collect()
}

#[test]
fn head_exclusion_clears_the_first_frames() {
    let a = walk(100);
    let ep = Episode::new(Signal::new("a", &a[..], 100, 1).unwrap());
    let params = Params {
        labeler: Labeler::RandomStride,
        exclude_head: 0.5,
        ..Params::default()
    };
    let l = annotate(&ep, &params).unwrap();
    assert!(l.key[..50].iter().all(|&k| !k));
    // (t mod 32) < 8 after the head: 64..72 and 96..100.
    assert_eq!(l.segments, vec![[64, 71], [96, 99]]);
}

#[test]
fn random_stride_is_periodic() {
    let a = walk(70);
    let ep = Episode::new(Signal::new("a", &a[..], 70, 1).unwrap());
    let params = Params {
        labeler: Labeler::RandomStride,
        exclude_head: 0.0,
        ..Params::default()
    };
    let l = annotate(&ep, &params).unwrap();
    assert_eq!(l.segments, vec![[0, 7], [32, 39], [64, 69]]);
    assert!(l.threshold.is_nan());
    assert!(l.ratio.iter().all(|&r| r == 0.0));
}

#[test]
fn external_mask_is_the_key_before_head_exclusion() {
    let a = walk(10);
    let ext = [0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0];
    let ep = Episode {
        external: Some(&ext),
        ..Episode::new(Signal::new("a", &a[..], 10, 1).unwrap())
    };
    let params = Params {
        labeler: Labeler::External,
        ..Params::default()
    };
    let l = annotate(&ep, &params).unwrap();
    // floor(0.2 * 10) = 2 head frames are cleared.
    assert_eq!(show(&l.key), "0010001110");
}

#[test]
fn the_last_frame_is_a_keyframe() {
    let a = walk(30);
    let ep = Episode::new(Signal::new("a", &a[..], 30, 1).unwrap());
    let params = Params {
        labeler: Labeler::Keyframes,
        keyframe_radius: 0,
        ..Params::default()
    };
    let l = annotate(&ep, &params).unwrap();
    assert!(l.keyframe[29]);
    assert!(l.key[29]);
}

#[test]
fn empty_episode_gives_empty_labels() {
    let a: [f64; 0] = [];
    let ep = Episode::new(Signal::new("a", &a[..], 0, 3).unwrap());
    let l = annotate(&ep, &Params::default()).unwrap();
    assert!(l.key.is_empty() && l.t_star.is_empty() && l.segments.is_empty());
}

#[test]
fn one_frame_episode_is_one_key_frame() {
    let a = [0.3, 0.2];
    let ep = Episode::new(Signal::new("a", &a[..], 1, 2).unwrap());
    let l = annotate(&ep, &Params::default()).unwrap();
    assert_eq!(l.key, vec![true]);
    assert_eq!(l.t_star, vec![1]);
    assert_eq!(l.threshold, 0.0);
}

#[test]
fn chunks_follow_t_star_and_mask_the_tail() {
    let a = [0.0, 10.0, 1.0, 11.0, 2.0, 12.0, 3.0, 13.0];
    let sig = Signal::new("a", &a[..], 4, 2).unwrap();
    let c = relabel_chunks(&sig, &[2, 2, 3, 4], 2).unwrap();
    assert_eq!(
        c.mask,
        vec![true, true, true, true, true, false, false, false]
    );
    assert_eq!(&c.targets[..4], &[2.0, 12.0, 3.0, 13.0]);
    assert_eq!(&c.targets[8..12], &[3.0, 13.0, 0.0, 0.0]);
    assert!(c.targets[12..].iter().all(|&x| x == 0.0));
}

#[test]
fn binary_like_needs_a_range_and_values_at_its_ends() {
    use msk_core::keyframes::binary_like;
    let steps: Vec<f64> = (0..100).map(|t| if t < 50 { -1.0 } else { 1.0 }).collect();
    assert!(binary_like(&steps));
    assert!(!binary_like(&[1.0; 100]));
    assert!(!binary_like(&[]));
    let ramp: Vec<f64> = (0..100).map(f64::from).collect();
    assert!(!binary_like(&ramp));
    let mut mid = steps.clone();
    mid[..5].fill(0.0); // 95% at the ends
    assert!(binary_like(&mid));
    mid[5] = 0.0; // 94%
    assert!(!binary_like(&mid));
    let mut nan = steps.clone();
    nan[3] = f64::NAN;
    assert!(!binary_like(&nan));
    let mut inf = steps;
    inf[3] = f64::INFINITY;
    assert!(!binary_like(&inf));
}

/// The bend score of windows past the DCT table (frames found by clamping, no padding)
/// equals the padded kernel's on windows both can run, longer and shorter than the episode.
#[test]
fn clamped_bend_equals_padded_bend() {
    use msk_core::dct::Scratch;
    use msk_core::signals::{bend_score, bend_score_clamped};
    let mut rng = common::Rng::new(8);
    let mut s = Scratch::default();
    for (t, m, w) in [
        (1, 3, 16),
        (2, 3, 16),
        (5, 1, 3),
        (30, 2, 2),
        (30, 3, 16),
        (30, 5, 61),
        (100, 3, 8),
        (12, 3, 40),
    ] {
        let p = rng.walk(t, m);
        let sig = Signal::new("positions", &p[..], t, m).unwrap();
        let (mut padded, mut clamped) = (Vec::new(), Vec::new());
        bend_score(&sig, w, &mut padded, &mut s);
        bend_score_clamped(&sig, w, &mut clamped, &mut s);
        assert_eq!(padded.len(), t);
        for (i, (a, b)) in padded.iter().zip(&clamped).enumerate() {
            assert!(
                (a - b).abs() <= 1e-12 + 1e-9 * a.abs(),
                "T = {t}, m = {m}, W = {w}, t = {i}: padded {a} != clamped {b}"
            );
        }
    }
}

#[test]
fn still_signals_give_zero_ratio_and_bend_at_any_window() {
    use msk_core::{bend as bend_score, high_ratio};
    // One frame, and constant actions: every velocity is 0, so r = 0 (step 4); one frame
    // of positions has s = 0, so b = 0 (step 6). Windows far past the episode included,
    // which no longer run the DCT's sums over zeros.
    let one = [0.3, -1.0, 2.5];
    let still = [0.3, -1.0, 2.5].repeat(40);
    for w in [2, 3, 16, 33, 4097, 1_000_000_000] {
        let sig = Signal::new("a", &one[..], 1, 3).unwrap();
        assert_eq!(high_ratio(&sig, w).unwrap(), vec![0.0]);
        assert_eq!(bend_score(&sig, w).unwrap(), vec![0.0]);
        if w <= 4097 {
            let sig = Signal::new("a", &still[..], 40, 3).unwrap();
            assert_eq!(high_ratio(&sig, w).unwrap(), vec![0.0; 40]);
        }
    }
}
