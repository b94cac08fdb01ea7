//! `Stop`: a batch gives up early, with `MskError::Stopped` and never labels, once its
//! flag is set, even inside one episode whose window makes it take hours.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a failing test should stop loudly
mod common;

use std::sync::mpsc;
use std::thread;
use std::time::Duration;

use common::Rng;
use msk_core::dct::{high_ratio_from_velocity, HighBasis, Scratch};
use msk_core::signals::bend_score;
use msk_core::{
    annotate, annotate_block, annotate_block_until, annotate_many, annotate_many_until,
    annotate_until, bend, bend_until, high_ratio, high_ratio_until, Block, Episode, MskError,
    Params, Signal, Stop,
};

/// A window that no episode here could finish in a test's lifetime: only the stop ends it.
const HOURS: usize = 1 << 40;

fn params(window: usize) -> Params {
    Params {
        window,
        ..Params::default()
    }
}

/// Runs `work` on a thread, sets `stop` once it has run for a moment, and returns what the
/// work returned, failing (rather than hanging) when it does not return within a minute.
fn stopped_while_running<R: Send + 'static>(
    stop: &Stop,
    work: impl FnOnce() -> R + Send + 'static,
) -> R {
    let (done, result) = mpsc::channel();
    thread::spawn(move || done.send(work()).unwrap());
    thread::sleep(Duration::from_millis(200));
    assert!(
        result.try_recv().is_err(),
        "the work finished before the stop"
    );
    stop.set();
    result
        .recv_timeout(Duration::from_secs(60))
        .expect("the work did not stop within a minute of its stop being set")
}

#[test]
fn a_stop_not_set_changes_nothing() {
    let mut rng = Rng::new(3);
    let (a, p) = (rng.walk(120, 3), rng.walk(120, 3));
    let a = Signal::new("actions", &a[..], 120, 3).unwrap();
    let p = Signal::new("positions", &p[..], 120, 3).unwrap();
    let eps = vec![
        Episode {
            positions: Some(p),
            ..Episode::new(a)
        };
        3
    ];
    let stop = Stop::new();
    // Each kernel: the W = 16 one, the matrix products, and the unfolded one past the table.
    for w in [16, 40, 4100] {
        let params = params(w);
        assert_eq!(
            annotate_many_until(&eps, &params, Some(&stop)).unwrap(),
            annotate_many(&eps, &params).unwrap()
        );
        assert_eq!(
            annotate_until(&eps[0], &params, &stop).unwrap(),
            annotate(&eps[0], &params).unwrap()
        );
        assert_eq!(
            high_ratio_until(&a, w, &stop).unwrap(),
            high_ratio(&a, w).unwrap()
        );
        assert_eq!(bend_until(&p, w, &stop).unwrap(), bend(&p, w).unwrap());
    }
}

#[test]
fn a_stop_set_before_the_batch_labels_nothing() {
    let a: Vec<f64> = (0..600).map(|t| f64::from(t).sin()).collect();
    let a = Signal::new("actions", &a[..], 600, 1).unwrap();
    let stop = Stop::new();
    stop.set();
    let eps = [Episode::new(a.slice_rows(0, 300)); 3];
    assert_eq!(
        annotate_many_until(&eps, &params(16), Some(&stop)),
        Err(MskError::Stopped)
    );
    let block = Block {
        actions: a,
        positions: None,
        gripper: None,
        gripper_episodes: None,
        ends: &[200, 600],
    };
    assert_eq!(
        annotate_block_until(&block, &params(16), Some(&stop)),
        Err(MskError::Stopped)
    );
    assert!(annotate_block(&block, &params(16)).is_ok());
}

#[test]
fn a_batch_stops_inside_an_episode_of_a_huge_window() {
    let mut rng = Rng::new(5);
    let a: &'static [f64] = Box::leak(rng.walk(120, 3).into_boxed_slice());
    let stop = Stop::new();
    let inside = stop.clone();
    let got = stopped_while_running(&stop, move || {
        let a = Signal::new("actions", a, 120, 3).unwrap();
        annotate_many_until(&[Episode::new(a)], &params(HOURS), Some(&inside))
    });
    assert_eq!(got, Err(MskError::Stopped));

    let stop = Stop::new();
    let inside = stop.clone();
    let got = stopped_while_running(&stop, move || {
        let block = Block {
            actions: Signal::new("actions", a, 120, 3).unwrap(),
            positions: None,
            gripper: None,
            gripper_episodes: None,
            ends: &[120],
        };
        annotate_block_until(&block, &params(HOURS), Some(&inside))
    });
    assert_eq!(got, Err(MskError::Stopped));
}

#[test]
fn the_kernels_that_grow_with_the_window_look_at_the_stop() {
    let mut rng = Rng::new(7);
    let cols: &'static [f64] = Box::leak(rng.walk(150, 2).into_boxed_slice());
    // The matrix-product kernel of the tabulated windows, on an episode long enough to take
    // many blocks, and the unfolded one past the table, on a short episode and on one whose
    // sums of squares alone (T^2 terms) take minutes.
    for (w, t) in [(4096, 1 << 17), (HOURS, 150), (HOURS, 400_000)] {
        let long: &'static [f64] = Box::leak(Rng::new(9).vec(t).into_boxed_slice());
        let stop = Stop::new();
        let mut s = Scratch::stopping(stop.clone());
        stopped_while_running(&stop, move || {
            let hb = HighBasis::new(w);
            let mut ratio = vec![0.0; t];
            high_ratio_from_velocity(&hb, long, t, &mut ratio, &mut s);
        });
    }
    // The bend score of a window past the table.
    let stop = Stop::new();
    let mut s = Scratch::stopping(stop.clone());
    stopped_while_running(&stop, move || {
        let p = Signal::new("positions", cols, 150, 2).unwrap();
        let mut out = Vec::new();
        bend_score(&p, HOURS, &mut out, &mut s);
    });
}

/// Runs `work` on a thread and returns what it returned, failing (rather than hanging)
/// where it has not returned within a minute.
fn within_a_minute<R: Send + 'static>(work: impl FnOnce() -> R + Send + 'static) -> R {
    let (done, result) = mpsc::channel();
    thread::spawn(move || done.send(work()).unwrap());
    result
        .recv_timeout(Duration::from_secs(60))
        .expect("no answer within a minute")
}

#[test]
fn a_bad_episode_is_reported_before_any_episode_is_labeled() {
    // Labeling the good episodes first took hours each at this window.
    let mut a = Rng::new(11).walk(300, 3);
    a[250 * 3 + 1] = f64::NAN;
    let a: &'static [f64] = Box::leak(a.into_boxed_slice());
    let got = within_a_minute(move || {
        let a = Signal::new("actions", a, 300, 3).unwrap();
        let eps: Vec<Episode<'_>> = (0..3)
            .map(|e| Episode::new(a.slice_rows(100 * e, 100 * (e + 1))))
            .collect();
        annotate_many(&eps, &params(HOURS))
    });
    let Err(MskError::InEpisode { index: 2, error }) = got else {
        panic!("expected episode 2 refused, got {got:?}");
    };
    assert!(matches!(
        *error,
        MskError::NonFinite {
            frame: 50,
            column: 1,
            ..
        }
    ));
    let got = within_a_minute(move || {
        let block = Block {
            actions: Signal::new("actions", a, 300, 3).unwrap(),
            positions: None,
            gripper: None,
            gripper_episodes: None,
            ends: &[100, 200, 300],
        };
        annotate_block(&block, &params(HOURS))
    });
    assert!(
        matches!(got, Err(MskError::InEpisode { index: 2, .. })),
        "{got:?}"
    );
}

#[test]
fn the_first_refused_episode_in_order_is_reported_whichever_worker_met_one() {
    // Episodes checked where they are labeled, on whichever thread: of two refused, the
    // error names the first in order, and a stop the caller did not set is no Stopped.
    let mut a = Rng::new(13).walk(4000, 2);
    a[(35 * 100 + 3) * 2] = f64::NAN; // episode 35
    a[(7 * 100 + 9) * 2 + 1] = f64::INFINITY; // episode 7
    let a = Signal::new("actions", &a[..], 4000, 2).unwrap();
    let eps: Vec<Episode<'_>> = (0..40)
        .map(|e| Episode::new(a.slice_rows(100 * e, 100 * (e + 1))))
        .collect();
    let stop = Stop::new();
    for _ in 0..20 {
        let got = annotate_many_until(&eps, &params(16), Some(&stop));
        assert!(
            matches!(&got, Err(MskError::InEpisode { index: 7, error }) if matches!(**error, MskError::NonFinite { frame: 9, column: 1, .. })),
            "{got:?}"
        );
        let ends: Vec<usize> = (1..=40).map(|e| 100 * e).collect();
        let block = Block {
            actions: a,
            positions: None,
            gripper: None,
            gripper_episodes: None,
            ends: &ends,
        };
        let got = annotate_block_until(&block, &params(16), Some(&stop));
        assert!(
            matches!(got, Err(MskError::InEpisode { index: 7, .. })),
            "{got:?}"
        );
    }
    assert!(!stop.is_set());
}

#[test]
fn relabeling_looks_at_the_stop_and_is_unchanged_without_one() {
    let mut rng = Rng::new(8);
    let a = rng.walk(3000, 4);
    let a = Signal::new("actions", &a[..], 3000, 4).unwrap();
    let t_star: Vec<i64> = (1..=3000).collect();
    let stop = Stop::new();
    // Past a million values, several looks at the stop.
    let h = 200;
    assert_eq!(
        msk_core::relabel_chunks_until(&a, &t_star, h, Some(&stop)).unwrap(),
        msk_core::relabel_chunks(&a, &t_star, h).unwrap()
    );
    stop.set();
    assert_eq!(
        msk_core::relabel_chunks_until(&a, &t_star, h, Some(&stop)),
        Err(MskError::Stopped)
    );
    // Short targets give up too: the stop is looked at before the first row.
    assert_eq!(
        msk_core::relabel_chunks_until(&a, &t_star, 1, Some(&stop)),
        Err(MskError::Stopped)
    );
}
