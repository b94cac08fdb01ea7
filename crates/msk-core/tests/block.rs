//! `annotate_block`: the per-episode labels of consecutive episodes, concatenated.
#![allow(clippy::unwrap_used)] // a failing test should stop loudly
mod common;

use common::Rng;
use msk_core::{
    annotate, annotate_block, Block, BlockLabels, Episode, Labeler, MskError, Params, Signal,
};

struct Data {
    ends: Vec<usize>,
    actions: Vec<f64>,
    positions: Vec<f64>,
    gripper: Vec<f64>,
}

/// Episodes of the given lengths: 4-d random-walk actions whose last column steps between
/// -1 and 1, 3-d positions and a 1-d gripper.
fn data(lengths: &[usize], seed: u64) -> Data {
    let mut rng = Rng::new(seed);
    let mut d = Data {
        ends: Vec::new(),
        actions: Vec::new(),
        positions: Vec::new(),
        gripper: Vec::new(),
    };
    let mut end = 0;
    for &t in lengths {
        let mut a = rng.walk(t, 4);
        for (i, row) in a.chunks_exact_mut(4).enumerate() {
            row[3] = if i > t / 2 { 1.0 } else { -1.0 };
        }
        d.actions.extend(a);
        d.positions.extend(rng.walk(t, 3));
        d.gripper
            .extend((0..t).map(|i| f64::from(u8::from(i % 37 > 20))));
        end += t;
        d.ends.push(end);
    }
    d
}

fn sig<'a>(name: &'static str, x: &'a [f64], cols: usize) -> Signal<'a> {
    Signal::new(name, x, x.len() / cols, cols).unwrap()
}

/// The block's labels built from `annotate` on each episode.
fn expected(block: &Block<'_>, params: &Params) -> BlockLabels {
    let mut out = BlockLabels::default();
    let mut lo = 0;
    for (e, &hi) in block.ends.iter().enumerate() {
        let uses = block.gripper_episodes.is_none_or(|m| m[e]);
        let ep = Episode {
            actions: block.actions.slice_rows(lo, hi),
            positions: block.positions.map(|p| p.slice_rows(lo, hi)),
            gripper: block.gripper.filter(|_| uses).map(|g| g.slice_rows(lo, hi)),
            external: None,
        };
        let l = annotate(&ep, params).unwrap();
        out.ratio.extend(l.ratio.iter().map(|&v| v as f32));
        out.bend.extend(l.bend.iter().map(|&v| v as f32));
        out.keyframe.extend(&l.keyframe);
        out.key.extend(&l.key);
        out.next_key_start.extend(&l.next_key_start);
        out.t_star.extend(&l.t_star);
        out.segment_counts.push(l.segments.len() as i64);
        out.segments.extend(&l.segments);
        out.threshold.push(l.threshold);
        lo = hi;
    }
    out
}

fn same(a: &BlockLabels, b: &BlockLabels) {
    assert_eq!(a.ratio, b.ratio);
    assert_eq!(a.bend, b.bend);
    assert_eq!(a.keyframe, b.keyframe);
    assert_eq!(a.key, b.key);
    assert_eq!(a.next_key_start, b.next_key_start);
    assert_eq!(a.t_star, b.t_star);
    assert_eq!(a.segments, b.segments);
    assert_eq!(a.segment_counts, b.segment_counts);
    assert_eq!(a.threshold.len(), b.threshold.len());
    for (x, y) in a.threshold.iter().zip(&b.threshold) {
        assert!(x == y || (x.is_nan() && y.is_nan()), "{x} != {y}");
    }
}

#[test]
fn block_equals_episode_by_episode() {
    let d = data(&[300, 1, 7, 16, 17, 250, 64], 3);
    let mask = [true, false, true, true, false, true, false];
    for labeler in [
        Labeler::Msk,
        Labeler::Keyframes,
        Labeler::Velocity,
        Labeler::LowVelocity,
        Labeler::RandomStride,
    ] {
        for (positions, gripper, gripper_episodes) in [
            (true, true, None),
            (false, false, None),
            (true, false, None),
            (false, true, Some(&mask[..])),
        ] {
            let params = Params {
                labeler,
                ..Params::default()
            };
            let block = Block {
                actions: sig("actions", &d.actions, 4),
                positions: positions.then(|| sig("positions", &d.positions, 3)),
                gripper: gripper.then(|| sig("gripper", &d.gripper, 1)),
                gripper_episodes,
                ends: &d.ends,
            };
            let got = annotate_block(&block, &params).unwrap();
            assert_eq!(got.key.len(), d.ends[d.ends.len() - 1]);
            assert_eq!(got.segment_counts.len(), d.ends.len());
            same(&got, &expected(&block, &params));
        }
    }
}

#[test]
fn block_takes_f32_and_empty_blocks() {
    let d = data(&[40, 90], 5);
    let a32: Vec<f32> = d.actions.iter().map(|&v| v as f32).collect();
    let a64: Vec<f64> = a32.iter().map(|&v| f64::from(v)).collect();
    let params = Params::default();
    let block32 = Block {
        actions: Signal::new("actions", &a32[..], a32.len() / 4, 4).unwrap(),
        positions: None,
        gripper: None,
        gripper_episodes: None,
        ends: &d.ends,
    };
    let block64 = Block {
        actions: sig("actions", &a64, 4),
        ..block32
    };
    same(
        &annotate_block(&block32, &params).unwrap(),
        &annotate_block(&block64, &params).unwrap(),
    );
    let none: Vec<f64> = Vec::new();
    let empty = Block {
        actions: Signal::new("actions", &none[..], 0, 4).unwrap(),
        positions: None,
        gripper: None,
        gripper_episodes: None,
        ends: &[],
    };
    let l = annotate_block(&empty, &params).unwrap();
    assert!(l.key.is_empty() && l.segment_counts.is_empty() && l.threshold.is_empty());
}

#[test]
fn block_errors() {
    let d = data(&[50, 60], 7);
    let params = Params::default();
    let base = Block {
        actions: sig("actions", &d.actions, 4),
        positions: None,
        gripper: None,
        gripper_episodes: None,
        ends: &d.ends,
    };
    let short = [50, 100];
    let err = annotate_block(
        &Block {
            ends: &short,
            ..base
        },
        &params,
    )
    .unwrap_err();
    assert!(
        matches!(err, MskError::BlockEnds { frames: 110, .. }),
        "{err}"
    );
    let backwards = [60, 50, 110];
    let err = annotate_block(
        &Block {
            ends: &backwards,
            ..base
        },
        &params,
    )
    .unwrap_err();
    assert!(err.to_string().contains("50 after 60"), "{err}");
    let mask = [true];
    let err = annotate_block(
        &Block {
            gripper_episodes: Some(&mask),
            ..base
        },
        &params,
    );
    assert!(matches!(
        err,
        Err(MskError::BlockCount {
            got: 1,
            expected: 2,
            ..
        })
    ));
    let few = &d.positions[..30];
    let err = annotate_block(
        &Block {
            positions: Some(sig("positions", few, 3)),
            ..base
        },
        &params,
    );
    assert!(matches!(
        err,
        Err(MskError::LengthMismatch {
            name: "positions",
            got: 10,
            expected: 110
        })
    ));
    let external = Params {
        labeler: Labeler::External,
        ..Params::default()
    };
    assert_eq!(
        annotate_block(&base, &external),
        Err(MskError::ExternalMissing)
    );
    // A NaN in the second episode names that episode and its local frame.
    let mut bad = d.actions.clone();
    bad[(50 + 3) * 4 + 1] = f64::NAN;
    let err = annotate_block(
        &Block {
            actions: sig("actions", &bad, 4),
            ..base
        },
        &params,
    )
    .unwrap_err();
    assert_eq!(
        err,
        MskError::InEpisode {
            index: 1,
            error: Box::new(MskError::NonFinite {
                name: "actions",
                frame: 3,
                column: 1
            })
        }
    );
    let bad_window = Params {
        window: 1,
        ..Params::default()
    };
    assert!(annotate_block(&base, &bad_window)
        .unwrap_err()
        .is_parameter_error());
}

#[test]
fn empty_signals_transpose_to_nothing() {
    let none: Vec<f64> = Vec::new();
    for cols in [0, 1, 3] {
        let s = Signal::new("actions", &none[..], 0, cols).unwrap();
        assert!(s.to_columns().is_empty());
    }
}

/// `annotate` and `high_ratio` keep one workspace per thread between calls: calls that
/// change the window, follow an episode too long to keep, or follow an error give what a
/// fresh workspace gives.
#[test]
fn kept_workspace_gives_fresh_results() {
    fn sig(x: &[f64]) -> Signal<'_> {
        Signal::new("actions", x, x.len() / 4, 4).unwrap()
    }
    let mut rng = Rng::new(11);
    let short = rng.walk(90, 4);
    let long = rng.walk(200_000, 4);
    let bad = vec![f64::NAN; 4 * 30];
    let fresh = |x: &[f64], w: usize| {
        let p = Params {
            window: w,
            ..Params::default()
        };
        msk_core::Workspace::new(w)
            .annotate(&Episode::new(sig(x)), &p)
            .unwrap()
    };
    let want: Vec<_> = [16, 8, 16].iter().map(|&w| fresh(&short, w)).collect();
    for (x, w) in [
        (&long, 16),
        (&short, 16),
        (&bad, 16),
        (&short, 8),
        (&short, 16),
    ] {
        let p = Params {
            window: w,
            ..Params::default()
        };
        let got = annotate(&Episode::new(sig(x)), &p);
        if x.len() == short.len() {
            let got = got.unwrap();
            let i = usize::from(w == 8);
            assert_eq!(got, want[i], "window {w}");
            assert_eq!(msk_core::high_ratio(&sig(x), w).unwrap(), want[i].ratio);
        } else if x[0].is_nan() {
            assert!(got.is_err());
        } else {
            assert_eq!(got.unwrap(), fresh(x, w));
        }
    }
    assert_eq!(want[0], want[2]);
}
