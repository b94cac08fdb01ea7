//! Frames per second of each stage on 600 episodes x 300 frames x 7 dims, one thread and all
//! threads: `cargo bench -p msk-core`. A program, not a test: it prints, it asserts nothing.
#![allow(clippy::unwrap_used)] // a benchmark program: a failure should stop it loudly

use std::hint::black_box;
use std::time::Instant;

use msk_core::{annotate, annotate_many, bend, high_ratio, Episode, Params, Signal};

const EPISODES: usize = 600;
const FRAMES: usize = 300;
const DIMS: usize = 7;

fn data() -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let mut state = 0x2545_F491_4F6C_DD1D_u64;
    let mut noise = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let mut actions = Vec::new();
    let mut positions = Vec::new();
    for _ in 0..EPISODES {
        let mut a = Vec::with_capacity(FRAMES * DIMS);
        let mut p = Vec::with_capacity(FRAMES * 3);
        let mut x = [0.0; DIMS];
        for t in 0..FRAMES {
            for (c, v) in x.iter_mut().enumerate() {
                *v += 0.01 * noise();
                a.push(if c == DIMS - 1 {
                    f64::from(u8::from(t > FRAMES / 2))
                } else {
                    *v
                });
            }
            p.extend_from_slice(&x[..3]);
        }
        actions.push(a);
        positions.push(p);
    }
    (actions, positions)
}

fn best_of<F: FnMut()>(runs: usize, mut f: F) -> f64 {
    (0..runs)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn report(name: &str, seconds: f64) {
    let fps = (EPISODES * FRAMES) as f64 / seconds;
    println!("{name:<28} {:>8.2} M frames/s", fps / 1e6);
}

fn main() {
    let (actions, positions) = data();
    let eps: Vec<Episode> = actions
        .iter()
        .zip(&positions)
        .map(|(a, p)| Episode {
            positions: Some(Signal::new("positions", &p[..], FRAMES, 3).unwrap()),
            ..Episode::new(Signal::new("actions", &a[..], FRAMES, DIMS).unwrap())
        })
        .collect();
    let params = Params::default();
    report(
        "high_ratio, 1 thread",
        best_of(5, || {
            for ep in &eps {
                black_box(high_ratio(&ep.actions, 16).unwrap());
            }
        }),
    );
    report(
        "bend_score, 1 thread",
        best_of(5, || {
            for ep in &eps {
                black_box(bend(ep.positions.as_ref().unwrap(), 16).unwrap());
            }
        }),
    );
    let mut ws = msk_core::Workspace::new(16);
    report(
        "annotate (workspace), 1 thread",
        best_of(5, || {
            for ep in &eps {
                black_box(ws.annotate(ep, &params).unwrap());
            }
        }),
    );
    for (name, p) in [
        (
            "  without bend",
            Params {
                use_bend: false,
                ..params
            },
        ),
        (
            "  without keyframes",
            Params {
                use_keyframes: false,
                ..params
            },
        ),
        (
            "  spectrum only",
            Params {
                use_bend: false,
                use_keyframes: false,
                ..params
            },
        ),
    ] {
        report(
            name,
            best_of(5, || {
                for ep in &eps {
                    black_box(ws.annotate(ep, &p).unwrap());
                }
            }),
        );
    }
    report(
        "annotate, 1 thread",
        best_of(5, || {
            for ep in &eps {
                black_box(annotate(ep, &params).unwrap());
            }
        }),
    );
    report(
        "annotate_many, all threads",
        best_of(5, || {
            black_box(annotate_many(&eps, &params).unwrap());
        }),
    );
}
