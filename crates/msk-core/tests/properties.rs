//! Invariants of the labels on arbitrary episodes (proptest).

use msk_core::{annotate, annotate_many, relabel_chunks, Episode, Labeler, Params, Signal};
use proptest::prelude::*;

fn episode_data() -> impl Strategy<Value = (usize, usize, Vec<f64>, Vec<f64>, Vec<f64>)> {
    (0usize..120, 1usize..5).prop_flat_map(|(t, d)| {
        (
            Just(t),
            Just(d),
            prop::collection::vec(-2.0f64..2.0, t * d),
            prop::collection::vec(-1.0f64..1.0, t * 3),
            prop::collection::vec(prop::bool::ANY.prop_map(f64::from), t),
        )
    })
}

fn params() -> impl Strategy<Value = Params> {
    (
        2usize..40,
        0.0f64..=1.0,
        0usize..6,
        0.0f64..0.9,
        prop::sample::select(Labeler::ALL.to_vec()),
        any::<bool>(),
        any::<bool>(),
    )
        .prop_map(
            |(window, q, min_len, exclude_head, labeler, use_bend, use_keyframes)| Params {
                window,
                q,
                min_len,
                exclude_head,
                labeler,
                use_bend,
                use_keyframes,
                ..Params::default()
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn labels_are_consistent((t, d, a, p, g) in episode_data(), params in params(),
                             with_p in any::<bool>(), with_g in any::<bool>()) {
        let ep = Episode {
            actions: Signal::new("actions", &a[..], t, d).unwrap(),
            positions: with_p.then(|| Signal::new("positions", &p[..], t, 3).unwrap()),
            gripper: with_g.then(|| Signal::new("gripper", &g[..], t, 1).unwrap()),
            external: Some(&g[..]),
        };
        let l = annotate(&ep, &params).unwrap();
        for len in [l.ratio.len(), l.bend.len(), l.keyframe.len(), l.key.len(),
                    l.next_key_start.len(), l.t_star.len()] {
            prop_assert_eq!(len, t);
        }
        prop_assert!(l.ratio.iter().all(|r| (0.0..=1.0 + 1e-12).contains(r)));
        let mut prev_end = -2i64;
        for &[s, e] in &l.segments {
            prop_assert!(0 <= s && s <= e && e < t as i64);
            prop_assert!(s > prev_end + 1, "segments must be disjoint and maximal");
            prev_end = e;
        }
        let covered: usize = l.segments.iter().map(|[s, e]| (e - s + 1) as usize).sum();
        prop_assert_eq!(covered, l.key.iter().filter(|&&k| k).count());
        let head = (params.exclude_head * t as f64).floor() as usize;
        prop_assert!(l.key.iter().take(head).all(|&k| !k));
        let starts: Vec<i64> = l.segments.iter().map(|s| s[0]).collect();
        for (i, (&ts, &k)) in l.t_star.iter().zip(&l.key).enumerate() {
            let i = i as i64;
            prop_assert!(ts > i);
            let later = starts.iter().any(|&s| s > i);
            if !k && later {
                prop_assert!(starts.contains(&ts), "skip frame {} points at {}", i, ts);
            } else {
                prop_assert_eq!(ts, i + 1);
            }
        }
        let chunks = relabel_chunks(&ep.actions, &l.t_star, 5).unwrap();
        for i in 0..t {
            for h in 0..5 {
                let k = l.t_star[i] as usize + h;
                let m = chunks.mask[i * 5 + h];
                prop_assert_eq!(m, k < t);
                for c in 0..d {
                    let want = if m { a[k * d + c] } else { 0.0 };
                    prop_assert_eq!(chunks.targets[(i * 5 + h) * d + c], want);
                }
            }
        }
    }

    #[test]
    fn batch_equals_one_by_one(data in prop::collection::vec(episode_data(), 0..6),
                               params in params()) {
        let eps: Vec<Episode> = data.iter().map(|(t, d, a, p, g)| Episode {
            actions: Signal::new("actions", &a[..], *t, *d).unwrap(),
            positions: Some(Signal::new("positions", &p[..], *t, 3).unwrap()),
            gripper: Some(Signal::new("gripper", &g[..], *t, 1).unwrap()),
            external: Some(&g[..]),
        }).collect();
        let batch = annotate_many(&eps, &params).unwrap();
        prop_assert_eq!(batch.len(), eps.len());
        for (ep, got) in eps.iter().zip(&batch) {
            let one = annotate(ep, &params).unwrap();
            prop_assert_eq!(one.key, got.key.clone());
            prop_assert_eq!(one.t_star, got.t_star.clone());
            prop_assert_eq!(one.ratio.len(), got.ratio.len());
            for (x, y) in one.ratio.iter().zip(&got.ratio) {
                prop_assert!(x.to_bits() == y.to_bits());
            }
        }
    }
}
