//! Every error the core reports, and that none of them panics.

use msk_core::params::{count, window};
use msk_core::{
    annotate, annotate_many, high_ratio, relabel_chunks, Episode, Labeler, MskError, Params, Signal,
};

fn actions() -> Vec<f64> {
    (0..60).map(|t| (f64::from(t) * 0.3).sin()).collect()
}

fn run(params: Params) -> Result<(), MskError> {
    let a = actions();
    let ep = Episode::new(Signal::new("actions", &a[..], 30, 2)?);
    annotate(&ep, &params).map(|_| ())
}

#[test]
fn bad_parameters() {
    let d = Params::default();
    let cases = [
        (Params { window: 1, ..d }, MskError::Window(1)),
        (
            Params { q: 1.5, ..d },
            MskError::Quantile {
                name: "q",
                value: 1.5,
            },
        ),
        (
            Params { q: -0.1, ..d },
            MskError::Quantile {
                name: "q",
                value: -0.1,
            },
        ),
        (
            Params { bend_q: 2.0, ..d },
            MskError::Quantile {
                name: "bend_q",
                value: 2.0,
            },
        ),
        (
            Params {
                exclude_head: 1.0,
                ..d
            },
            MskError::ExcludeHead(1.0),
        ),
        (
            Params {
                exclude_head: -0.5,
                ..d
            },
            MskError::ExcludeHead(-0.5),
        ),
        (
            Params {
                bend_cutoff: -1.0,
                ..d
            },
            MskError::BadReal {
                name: "bend_cutoff",
                value: -1.0,
            },
        ),
        (
            Params {
                stop_frac: f64::INFINITY,
                ..d
            },
            MskError::BadReal {
                name: "stop_frac",
                value: f64::INFINITY,
            },
        ),
    ];
    for (params, want) in cases {
        let got = run(params).unwrap_err();
        assert_eq!(got, want);
        assert!(got.is_parameter_error());
    }
}

#[test]
fn nan_quantile_is_refused() {
    let got = run(Params {
        q: f64::NAN,
        ..Params::default()
    })
    .unwrap_err();
    assert!(matches!(got, MskError::Quantile { name: "q", .. }), "{got}");
}

#[test]
fn negative_counts_and_small_windows() {
    assert_eq!(
        count("min_len", -1),
        Err(MskError::Negative {
            name: "min_len",
            value: -1
        })
    );
    assert_eq!(count("keyframe_radius", 3), Ok(3));
    assert_eq!(window(1), Err(MskError::Window(1)));
    assert_eq!(window(-4), Err(MskError::Window(-4)));
    assert_eq!(window(2), Ok(2));
    assert_eq!(window(100_000), Ok(100_000));
    let a = actions();
    let s = Signal::new("actions", &a[..], 30, 2).unwrap();
    assert_eq!(high_ratio(&s, 1), Err(MskError::Window(1)));
}

#[test]
fn unknown_labeler() {
    let got = "vlm".parse::<Labeler>().unwrap_err();
    assert_eq!(got, MskError::UnknownLabeler("vlm".into()));
    assert!(got.to_string().contains("random-stride"));
    for l in Labeler::ALL {
        assert_eq!(l.name().parse::<Labeler>(), Ok(l));
    }
}

#[test]
fn non_finite_values_name_frame_and_column() {
    let mut a = actions();
    a[7] = f64::NAN;
    let ep = Episode::new(Signal::new("actions", &a[..], 30, 2).unwrap());
    let got = annotate(&ep, &Params::default()).unwrap_err();
    assert_eq!(
        got,
        MskError::NonFinite {
            name: "actions",
            frame: 3,
            column: 1
        }
    );
    assert!(!got.is_parameter_error());
    let a = actions();
    let p = vec![f32::INFINITY; 90];
    let ep = Episode {
        positions: Some(Signal::new("positions", &p[..], 30, 3).unwrap()),
        ..Episode::new(Signal::new("actions", &a[..], 30, 2).unwrap())
    };
    let got = annotate(&ep, &Params::default()).unwrap_err();
    assert_eq!(
        got,
        MskError::NonFinite {
            name: "positions",
            frame: 0,
            column: 0
        }
    );
}

#[test]
fn a_nan_in_a_signal_the_labels_do_not_read_is_no_error() {
    // SPEC section 6 refuses "NaN or Inf in used signals": positions feed the bend term,
    // the stop keyframes and the keyframes labeler, the gripper the keyframe terms.
    let a = actions();
    let p = vec![f64::NAN; 90];
    let g = vec![f64::NAN; 30];
    let ep = Episode {
        positions: Some(Signal::new("positions", &p[..], 30, 3).unwrap()),
        gripper: Some(Signal::new("gripper", &g[..], 30, 1).unwrap()),
        ..Episode::new(Signal::new("actions", &a[..], 30, 2).unwrap())
    };
    let alone = Episode::new(Signal::new("actions", &a[..], 30, 2).unwrap());
    let unused = [
        Params {
            labeler: Labeler::Velocity,
            ..Params::default()
        },
        Params {
            labeler: Labeler::RandomStride,
            ..Params::default()
        },
        Params {
            use_bend: false,
            use_keyframes: false,
            ..Params::default()
        },
    ];
    // Compared as printed: a threshold of NaN (no quantile) is then equal to itself.
    let same = |x: &Episode<'_>, y: &Episode<'_>, params: &Params| {
        format!("{:?}", annotate(x, params)) == format!("{:?}", annotate(y, params))
    };
    for params in unused {
        assert!(annotate(&ep, &params).is_ok(), "{params:?}");
        assert!(same(&ep, &alone, &params), "{params:?}");
    }
    let used = [
        (Params::default(), "positions"),
        (
            Params {
                use_keyframes: false,
                ..Params::default()
            },
            "positions",
        ),
        (
            Params {
                labeler: Labeler::Keyframes,
                ..Params::default()
            },
            "positions",
        ),
    ];
    for (params, name) in used {
        let got = annotate(&ep, &params).unwrap_err();
        assert!(
            matches!(got, MskError::NonFinite { name: n, .. } if n == name),
            "{got:?}"
        );
    }
    // Without positions, msk without keyframes reads no gripper; with them, it does.
    let gripper_only = Episode {
        positions: None,
        ..ep
    };
    let no_keyframes = Params {
        use_keyframes: false,
        ..Params::default()
    };
    assert!(same(&gripper_only, &alone, &no_keyframes));
    let got = annotate(&gripper_only, &Params::default()).unwrap_err();
    assert!(
        matches!(
            got,
            MskError::NonFinite {
                name: "gripper",
                ..
            }
        ),
        "{got:?}"
    );
    // Lengths are checked whatever is read.
    let short = vec![0.0; 29];
    let mismatched = Episode {
        gripper: Some(Signal::new("gripper", &short[..], 29, 1).unwrap()),
        ..alone
    };
    let velocity = Params {
        labeler: Labeler::Velocity,
        ..Params::default()
    };
    assert!(matches!(
        annotate(&mismatched, &velocity),
        Err(MskError::LengthMismatch {
            name: "gripper",
            ..
        })
    ));
}

#[test]
fn lengths_must_agree() {
    let a = actions();
    let p = vec![0.0; 29 * 3];
    let g = vec![0.0; 31];
    let base = Episode::new(Signal::new("actions", &a[..], 30, 2).unwrap());
    let ep = Episode {
        positions: Some(Signal::new("positions", &p[..], 29, 3).unwrap()),
        ..base
    };
    assert_eq!(
        annotate(&ep, &Params::default()).unwrap_err(),
        MskError::LengthMismatch {
            name: "positions",
            got: 29,
            expected: 30
        }
    );
    let ep = Episode {
        gripper: Some(Signal::new("gripper", &g[..], 31, 1).unwrap()),
        ..base
    };
    assert_eq!(
        annotate(&ep, &Params::default()).unwrap_err(),
        MskError::LengthMismatch {
            name: "gripper",
            got: 31,
            expected: 30
        }
    );
}

#[test]
fn shapes_and_zero_width() {
    let a = actions();
    assert_eq!(
        Signal::new("actions", &a[..], 7, 7).unwrap_err(),
        MskError::Shape {
            name: "actions",
            len: 60,
            rows: 7,
            cols: 7
        }
    );
    let empty: [f64; 0] = [];
    assert_eq!(
        Signal::new("actions", &empty[..], 5, 0).unwrap_err(),
        MskError::ZeroWidth { name: "actions" }
    );
}

#[test]
fn external_mask_errors() {
    let a = actions();
    let params = Params {
        labeler: Labeler::External,
        ..Params::default()
    };
    let base = Episode::new(Signal::new("actions", &a[..], 30, 2).unwrap());
    assert_eq!(
        annotate(&base, &params).unwrap_err(),
        MskError::ExternalMissing
    );
    let short = vec![0.0; 29];
    let ep = Episode {
        external: Some(&short),
        ..base
    };
    assert_eq!(
        annotate(&ep, &params).unwrap_err(),
        MskError::ExternalLength {
            got: 29,
            expected: 30
        }
    );
    let mut bad = vec![0.0; 30];
    bad[4] = 0.5;
    let ep = Episode {
        external: Some(&bad),
        ..base
    };
    assert_eq!(
        annotate(&ep, &params).unwrap_err(),
        MskError::ExternalValue {
            frame: 4,
            value: 0.5
        }
    );
}

#[test]
fn batch_errors_name_the_episode() {
    let a = actions();
    let mut b = actions();
    b[0] = f64::INFINITY;
    let good = Episode::new(Signal::new("actions", &a[..], 30, 2).unwrap());
    let bad = Episode::new(Signal::new("actions", &b[..], 30, 2).unwrap());
    let got = annotate_many(&[good, good, bad, good], &Params::default()).unwrap_err();
    assert!(
        got.to_string()
            .starts_with("episode 2: actions holds a non-finite value"),
        "{got}"
    );
    assert!(!got.is_parameter_error());
    let got = annotate_many(
        &[good],
        &Params {
            window: 0,
            ..Params::default()
        },
    )
    .unwrap_err();
    assert_eq!(got, MskError::Window(0));
}

#[test]
fn relabel_errors() {
    let a = actions();
    let s = Signal::new("actions", &a[..], 30, 2).unwrap();
    assert_eq!(
        relabel_chunks(&s, &[1, 2], 4).unwrap_err(),
        MskError::LengthMismatch {
            name: "t_star",
            got: 2,
            expected: 30
        }
    );
    let mut ts: Vec<i64> = (1..=30).collect();
    ts[3] = -2;
    assert_eq!(
        relabel_chunks(&s, &ts, 4).unwrap_err(),
        MskError::TStar {
            frame: 3,
            value: -2
        }
    );
    // A horizon whose chunks cannot exist is an error, not an overflow or an abort.
    let ts: Vec<i64> = (1..=30).collect();
    for horizon in [usize::MAX / 4, 1 << 58] {
        let got = relabel_chunks(&s, &ts, horizon).unwrap_err();
        assert_eq!(
            got,
            MskError::ChunksTooLarge {
                frames: 30,
                horizon,
                dims: 2
            }
        );
        assert!(got.is_parameter_error());
    }
}
