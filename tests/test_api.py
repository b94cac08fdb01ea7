"""The Python API: shapes, dtypes, errors, and the label invariants under hypothesis."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import skip_cli
from skip_cli.exceptions import DataError, ParameterError, SkipError


def demo(t: int = 120, d: int = 4, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    a = np.cumsum(rng.normal(scale=0.02, size=(t, d)), axis=0)
    p = np.cumsum(rng.normal(scale=0.01, size=(t, 3)), axis=0)
    g = (np.arange(t) > t // 2).astype(np.float64)
    return a, p, g


def test_labels_have_documented_types() -> None:
    a, p, g = demo()
    out = skip_cli.annotate(a, p, g)
    assert len(out) == 120
    assert out.ratio.dtype == np.float64 and out.bend.dtype == np.float64
    assert out.key.dtype == np.bool_ and out.keyframe.dtype == np.bool_
    assert out.next_key_start.dtype == np.int64 and out.t_star.dtype == np.int64
    assert out.segments.dtype == np.int64 and out.segments.shape[1] == 2
    assert isinstance(out.threshold, float) and np.isfinite(out.threshold)


def test_one_dim_actions_equal_one_column() -> None:
    a, _, _ = demo(d=1)
    one = skip_cli.annotate(a[:, 0])
    two = skip_cli.annotate(a)
    np.testing.assert_array_equal(one.ratio, two.ratio)
    np.testing.assert_array_equal(one.t_star, two.t_star)


def test_non_contiguous_and_integer_input_is_accepted() -> None:
    a, p, _ = demo(d=6)
    strided = a[:, ::2]
    assert not strided.flags.c_contiguous
    got = skip_cli.annotate(strided, p)
    want = skip_cli.annotate(np.ascontiguousarray(strided), p)
    np.testing.assert_array_equal(got.key, want.key)
    ints = (a * 1000).astype(np.int32)
    got = skip_cli.annotate(ints)
    want = skip_cli.annotate(ints.astype(np.float64))
    np.testing.assert_array_equal(got.ratio, want.ratio)


def unaligned(x: np.ndarray) -> np.ndarray:
    """``x`` copied into a buffer at an odd byte offset: C-contiguous but not aligned."""
    raw = np.zeros(x.nbytes + 1, dtype=np.uint8)
    out = raw[1:].view(x.dtype).reshape(x.shape)
    out[...] = x
    assert out.flags.c_contiguous and not out.flags.aligned
    return out


def test_unaligned_input_is_copied_not_read_as_a_slice() -> None:
    """A view at an odd byte offset (of a buffer, a memory map at an odd header length) is
    C-contiguous but unaligned: read as a Rust slice it would be undefined behaviour."""
    from skip_cli import _msk

    a, p, g = demo(seed=3)
    want = skip_cli.annotate(a, p, g)
    got = skip_cli.annotate(unaligned(a), unaligned(p), unaligned(g))
    for name in ("ratio", "bend", "key", "t_star"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), name)
    many = skip_cli.annotate_many([(unaligned(a), unaligned(p), unaligned(g))])
    np.testing.assert_array_equal(many[0].ratio, want.ratio)
    np.testing.assert_array_equal(skip_cli.high_ratio(unaligned(a)), want.ratio)
    np.testing.assert_array_equal(skip_cli.bend_score(unaligned(p)), want.bend)
    targets, mask = skip_cli.relabel_chunks(unaligned(a), unaligned(want.t_star), 5)
    want_targets, want_mask = skip_cli.relabel_chunks(a, want.t_star, 5)
    np.testing.assert_array_equal(targets, want_targets)
    np.testing.assert_array_equal(mask, want_mask)
    ext = (np.arange(len(a)) % 7 < 3).astype(np.float64)
    np.testing.assert_array_equal(
        skip_cli.annotate(a, labeler="external", external=unaligned(ext)).key,
        skip_cli.annotate(a, labeler="external", external=ext).key,
    )
    # The extension itself refuses what the Python layer would have copied.
    with pytest.raises(DataError, match="aligned"):
        _msk.high_ratio(unaligned(a), 16)
    with pytest.raises(DataError, match="t_star must be a C-contiguous, aligned array"):
        _msk.relabel_chunks(a, unaligned(want.t_star), 5)


def test_big_endian_input_is_read_correctly() -> None:
    a, _, _ = demo()
    got = skip_cli.high_ratio(a.astype(">f8"))
    np.testing.assert_array_equal(got, skip_cli.high_ratio(a))


@pytest.mark.parametrize("scale", [2.0**-700, 2.0**600, 1e-170, 1e160, 1e300])
def test_labels_do_not_depend_on_the_signals_scale(scale: float) -> None:
    """Every quantity of the labels is scale-free; far out of the range where squares are
    normal numbers (1e160 squared overflows, 1e-170 squared underflows) they gave ratios and
    bends of 0 everywhere, and no key segments. A power of two gives the same labels bit for
    bit, any other scale the same but for the last bits of the floats."""
    a, p, g = demo(t=200, seed=4)
    want = skip_cli.annotate(a, p, g)
    got = skip_cli.annotate(a * scale, p * scale, g)
    exact = np.log2(scale).is_integer()
    for name in ("ratio", "bend"):
        if exact:
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), name)
        else:
            np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=1e-12)
    assert want.ratio.max() > 0.1 and want.bend.max() > 0.1
    for name in ("key", "keyframe", "t_star", "segments"):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), name)
    np.testing.assert_allclose(skip_cli.high_ratio(a * scale), want.ratio, rtol=1e-12)
    np.testing.assert_allclose(skip_cli.bend_score(p * scale), want.bend, rtol=1e-12)
    many = skip_cli.annotate_many([(a * scale, p * scale, g), (a, p, g)])
    np.testing.assert_array_equal(many[0].key, want.key)
    np.testing.assert_array_equal(many[1].ratio, want.ratio)


def test_several_grippers_each_give_keyframes() -> None:
    a, p, _ = demo(t=100)
    g = np.zeros((100, 2))
    g[40:, 0] = 1.0
    g[70:, 1] = 1.0
    out = skip_cli.annotate(a, p, g, use_bend=False, labeler="keyframes")
    assert out.keyframe[40] and out.keyframe[70]
    single = skip_cli.annotate(a, p, g[:, 0], labeler="keyframes")
    assert single.keyframe[40] and not single.keyframe[70]


def test_annotate_many_keeps_order_and_equals_annotate() -> None:
    eps = [demo(t=50 + 13 * i, seed=i) for i in range(9)]
    eps[3] = (eps[3][0], None, None)
    many = skip_cli.annotate_many(eps, window=8, q=0.6)
    for ep, got in zip(eps, many, strict=True):
        one = skip_cli.annotate(*ep, window=8, q=0.6)
        np.testing.assert_array_equal(got.ratio, one.ratio)
        np.testing.assert_array_equal(got.t_star, one.t_star)
        np.testing.assert_array_equal(got.segments, one.segments)


def test_annotate_many_takes_any_array_like_as_annotate_does() -> None:
    """Native arrays go to the core as they are; anything else (lists, ints, F order, big
    endian, 1-D, a generator, list episodes) is converted first: the labels are the same."""
    base = [demo(t=60 + 7 * i, seed=10 + i) for i in range(8)]
    a0, p0, g0 = base[0]
    variants: list[object] = [
        (a0.astype(np.float32), p0.astype(np.float32), g0.astype(np.float32)),
        (np.asfortranarray(a0), p0, g0.reshape(-1, 1)),
        (a0.astype(">f8"), p0, g0),
        (a0.tolist(), p0.tolist(), g0.tolist()),
        [a0, p0, (g0 > 0).astype(np.int64)],
        (a0[:, 0].copy(), None, None),
        (a0[::1, ::2], p0[:, :2], None),
    ]
    eps = base + variants
    expected = [skip_cli.annotate(*ep) for ep in eps]  # type: ignore[misc]
    for got_all in (skip_cli.annotate_many(eps), skip_cli.annotate_many(iter(eps))):
        assert len(got_all) == len(eps)
        for one, got in zip(expected, got_all, strict=True):
            for name in ("ratio", "bend", "keyframe", "key", "t_star", "segments"):
                np.testing.assert_array_equal(getattr(got, name), getattr(one, name))
    with pytest.raises(DataError, match=r"episode 2: expected \(actions, positions, gripper\)"):
        skip_cli.annotate_many([base[0], base[1], (a0, p0)])
    with pytest.raises(DataError, match="numeric"):
        skip_cli.annotate_many([base[0], (np.array(["a", "b"]), None, None)])


def test_annotate_many_names_the_episode_of_every_data_error() -> None:
    ok = demo(t=30)
    a = ok[0]
    cases: list[tuple[object, str]] = [
        ((np.zeros((30, 0)), None, None), "episode 2: actions has zero columns"),
        ((a[:, :, None], None, None), r"episode 2: actions must have shape"),
        ((np.array(["x"] * 30), None, None), "episode 2: actions must be numeric"),
        (([[1.0, 2.0], [3.0]], None, None), "episode 2: actions cannot be read as an array"),
        ((a, np.zeros((29, 3)), None), "episode 2: positions has 29 frames"),
        (a.T.copy(), "episode 2: expected a tuple .* got ndarray"),
    ]
    for bad, message in cases:
        with pytest.raises(DataError, match=message):
            skip_cli.annotate_many([ok, ok, bad])  # type: ignore[list-item]
    with pytest.raises(DataError, match=r"sequence of .* tuples, got an array"):
        skip_cli.annotate_many(a)  # type: ignore[arg-type]
    for not_episodes, called in ((None, "NoneType"), (5, "int"), ("abc", "str")):
        with pytest.raises(DataError, match=rf"sequence of .* tuples, got {called}$"):
            skip_cli.annotate_many(not_episodes)  # type: ignore[arg-type]
    with pytest.raises(DataError, match="external must be a sequence of one mask per episode"):
        skip_cli.annotate_many([ok], labeler="external", external=5)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=r"stop must be a skip_cli\.Stop or None, got True"):
        skip_cli.annotate_many([ok], stop=True)  # type: ignore[arg-type]
    # The first refused episode in input order, whatever the kind of a later one's error (a
    # later shape error was reported before an earlier NaN).
    nan = (np.full((30, 4), np.nan), None, None)
    lates = [
        (np.zeros((30, 0)), None, None),  # the core's own checks
        (a, np.zeros((29, 3)), None),
        (np.zeros((30, 2, 2)), None, None),  # the Python layer's, before the core's
        (None, None, None),
        (a, None),
        None,
    ]
    for late in lates:
        with pytest.raises(DataError, match="episode 1: actions holds a non-finite"):
            skip_cli.annotate_many([ok, nan, ok, late])  # type: ignore[list-item]
    masks = [np.ones(30), np.ones(30), np.ones((30, 2))]
    with pytest.raises(DataError, match="episode 1: actions holds a non-finite"):
        skip_cli.annotate_many([ok, nan, ok], labeler="external", external=masks)
    masks = [np.ones(30), np.ones(29), np.ones((30, 2))]
    with pytest.raises(DataError, match="episode 1: external mask has 29 entries"):
        skip_cli.annotate_many([ok, ok, ok], labeler="external", external=iter(masks))
    masks = [np.ones(30), np.ones((30, 2))]
    with pytest.raises(DataError, match=r"episode 1: external mask must have shape \(T,\)"):
        skip_cli.annotate_many([ok, ok], labeler="external", external=masks)
    with pytest.raises(ParameterError, match="only read by labeler='external'"):
        skip_cli.annotate_many([ok], external=[np.ones(30)])
    # The switches take numpy's booleans and 0/1 as True and False.
    for off in (False, np.False_, 0):
        got = skip_cli.annotate_many([ok], use_bend=off)[0]
        assert not got.bend.any()


def test_relabel_chunks_refuses_what_is_no_frame_index() -> None:
    a, _, _ = demo(t=30, d=2)
    ts = np.arange(1, 31)
    with pytest.raises(DataError, match="t_star must be a 1-D integer array, got float64"):
        skip_cli.relabel_chunks(a, ts + 0.7, 4)
    with pytest.raises(DataError, match=r"t_star must be a 1-D integer array, .*\(5, 6\)"):
        skip_cli.relabel_chunks(a, ts.reshape(5, 6), 4)
    with pytest.raises(DataError, match=f"t_star holds {2**64 - 5}, past any frame"):
        skip_cli.relabel_chunks(a, np.full(30, 2**64 - 5, dtype=np.uint64), 4)
    bad = a.copy()
    bad[3, 1] = np.nan
    with pytest.raises(DataError, match="actions holds a non-finite value"):
        skip_cli.relabel_chunks(bad, ts, 4)
    same, _ = skip_cli.relabel_chunks(a, ts.astype(np.uint16), 4)
    np.testing.assert_array_equal(same, skip_cli.relabel_chunks(a, ts, 4)[0])


def test_annotate_many_external_masks() -> None:
    eps = [demo(t=40, seed=i) for i in range(3)]
    masks = [np.zeros(40, dtype=bool) for _ in eps]
    for i, m in enumerate(masks):
        m[20 + i : 30] = True
    out = skip_cli.annotate_many(eps, labeler="external", external=masks)
    for i, o in enumerate(out):
        np.testing.assert_array_equal(o.segments, [[20 + i, 29]])
    with pytest.raises(DataError, match="external holds 2 masks for 3 episodes"):
        skip_cli.annotate_many(eps, labeler="external", external=masks[:2])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"window": 1}, "window must be at least 2, got 1"),
        ({"window": -3}, "window must be at least 2, got -3"),
        ({"window": 2**70}, f"window must be below 2\\*\\*63, got {2**70}"),
        ({"window": float("nan")}, "window must be an integer, got nan"),
        ({"window": float("inf")}, "window must be an integer, got inf"),
        ({"window": 2.7}, "window must be an integer, got 2.7"),
        ({"min_len": "three"}, "min_len must be an integer, got 'three'"),
        ({"min_len": -(2**70)}, "min_len must be non-negative"),
        ({"q": "x"}, "q must be a number, got 'x'"),
        ({"q": 1.2}, r"q must lie in \[0, 1\], got 1.2"),
        ({"bend_q": -0.1}, r"bend_q must lie in \[0, 1\]"),
        ({"min_len": -1}, "min_len must be non-negative, got -1"),
        ({"keyframe_radius": -2}, "keyframe_radius must be non-negative"),
        ({"bend_expand": -2}, "bend_expand must be non-negative"),
        ({"exclude_head": 1.0}, r"exclude_head must lie in \[0, 1\)"),
        ({"labeler": "vlm"}, 'unknown labeler "vlm"'),
        # Strings are no numbers and no switches ("false" would be True).
        ({"window": "16"}, "window must be an integer, got '16'"),
        ({"q": "0.5"}, "q must be a number, got '0.5'"),
        ({"use_bend": "false"}, "use_bend must be True or False, got 'false'"),
        ({"use_keyframes": 2}, "use_keyframes must be True or False, got 2"),
        # A switch is no count and no level (True would be a radius of 1, a q of 1.0), and a
        # complex number no level (numpy's would lose its imaginary part with a warning).
        ({"keyframe_radius": True}, "keyframe_radius must be an integer, got True"),
        ({"window": np.True_}, "window must be an integer, got np.True_"),
        ({"min_len": False}, "min_len must be an integer, got False"),
        ({"q": True}, "q must be a number, got True"),
        ({"stop_frac": np.False_}, "stop_frac must be a number, got np.False_"),
        ({"bend_expand": np.array(True)}, r"bend_expand must be an integer, got array\(True\)"),
        ({"bend_q": np.array(True)}, r"bend_q must be a number, got array\(True\)"),
        ({"q": 0.75 + 0j}, r"q must be a number, got \(0.75\+0j\)"),
        ({"bend_q": np.complex128(0.75 + 1j)}, "bend_q must be a number"),
        # Masks for another labeler would be ignored.
        ({"external": np.ones(120)}, "only read by labeler='external', not 'msk'"),
    ],
)
def test_parameter_errors(kwargs: dict[str, object], message: str) -> None:
    a, p, g = demo()
    with pytest.raises(ParameterError, match=message) as info:
        skip_cli.annotate(a, p, g, **kwargs)  # type: ignore[arg-type]
    assert isinstance(info.value, ValueError) and isinstance(info.value, SkipError)


def test_counts_past_int64_act_as_any_count_past_the_episode() -> None:
    a, p, g = demo()
    huge = skip_cli.annotate(a, p, g, min_len=2**70, keyframe_radius=2**70, bend_expand=2**70)
    big = skip_cli.annotate(a, p, g, min_len=10**6, keyframe_radius=10**6, bend_expand=10**6)
    np.testing.assert_array_equal(huge.key, big.key)


def _ratio_by_definition(a: np.ndarray, w: int) -> np.ndarray:
    """SPEC steps 1-4 written out for one episode: each window built by clamping, its DCT-II
    high half summed row by row (so that a long window needs no (W, W) matrix)."""
    t_len = len(a)
    v = np.vstack([np.zeros((1, a.shape[1])), np.diff(a, axis=0)])
    n = np.arange(w)
    windows = v[np.clip(np.arange(t_len)[:, None] - w // 2 + n, 0, t_len - 1)]  # (T, W, d)
    total = (windows**2).sum(axis=(1, 2))
    high = np.zeros(t_len)
    for k in range((w + 1) // 2, w):
        basis = np.sqrt(2.0 / w) * np.cos(np.pi * (2 * n + 1) * k / (2 * w))
        high += (np.einsum("twd,w->td", windows, basis) ** 2).sum(axis=1)
    ratio = np.where(total > 1e-12 * total.max(), high / np.where(total > 0, total, 1), 0.0)
    return np.where(ratio <= 1e-12, 0.0, ratio)


@pytest.mark.parametrize("w", [4097, 6000])
def test_windows_past_the_table_follow_the_definition(w: int) -> None:
    """SPEC section 2: any W >= 2 is valid; past 4096 the core takes kernels whose memory
    does not grow with W."""
    a, p, g = demo(t=40, d=2)
    np.testing.assert_allclose(
        skip_cli.high_ratio(a, window=w), _ratio_by_definition(a, w), rtol=1e-9, atol=1e-12
    )
    labels = skip_cli.annotate(a, p, g, window=w)
    assert len(labels) == 40 and np.isfinite(labels.bend).all()
    assert labels.key[np.flatnonzero(labels.keyframe)].all()


def test_relabel_chunks_more_than_the_memory_available_is_refused(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The kernel grants what it has not got (overcommit), and the OOM killer ends the
    process once the chunks are written: what needs more than MemAvailable is refused."""
    from skip_cli import _core

    available = _core.available_memory()
    assert available is None or available > 0
    a, _, _ = demo(t=30, d=2)
    ts = np.arange(1, 31)
    need = 30 * 4 * (2 * 8 + 1)  # the targets' float64 values and the mask's bytes
    monkeypatch.setattr(_core, "available_memory", lambda: need - 1)
    with pytest.raises(ParameterError, match=r"do not fit in memory: 0.0 GiB, 0.0 GiB available"):
        skip_cli.relabel_chunks(a, ts, 4)
    monkeypatch.setattr(_core, "available_memory", lambda: need)
    assert skip_cli.relabel_chunks(a, ts, 4)[0].shape == (30, 4, 2)
    monkeypatch.setattr(_core, "available_memory", lambda: None)
    assert skip_cli.relabel_chunks(a, ts, 4)[1].shape == (30, 4)


def test_relabel_chunks_too_large_or_huge_horizon() -> None:
    a, _, _ = demo(t=20)
    ts = np.arange(1, 21)
    with pytest.raises(ParameterError, match="do not fit in memory"):
        skip_cli.relabel_chunks(a, ts, 2**62)
    with pytest.raises(ParameterError, match=r"horizon must be below 2\*\*63"):
        skip_cli.relabel_chunks(a, ts, 2**70)


def test_data_errors() -> None:
    a, p, _ = demo()
    bad = a.copy()
    bad[5, 2] = np.nan
    with pytest.raises(DataError, match=r"actions holds a non-finite value .* frame 5, column 2"):
        skip_cli.annotate(bad)
    with pytest.raises(DataError, match="positions has 119 frames but actions have 120"):
        skip_cli.annotate(a, p[:-1])
    with pytest.raises(DataError, match=r"gripper .* non-finite"):
        skip_cli.annotate(a, p, np.full(120, np.inf))
    with pytest.raises(DataError, match="zero columns"):
        skip_cli.annotate(np.zeros((10, 0)))
    with pytest.raises(DataError, match=r"shape \(T,\) or \(T, d\)"):
        skip_cli.annotate(np.zeros((10, 2, 2)))
    with pytest.raises(DataError, match="numeric"):
        skip_cli.annotate(np.array(["a", "b"]))
    with pytest.raises(DataError, match="external mask has 3 entries, the episode has 120"):
        skip_cli.annotate(a, labeler="external", external=[0, 1, 0])
    with pytest.raises(DataError, match="external mask holds 2 at frame 0"):
        skip_cli.annotate(a, labeler="external", external=np.full(120, 2))
    for shape in ((2, 60), (120, 1, 1), (1, 120)):
        with pytest.raises(DataError, match=r"external mask must have shape \(T,\)"):
            skip_cli.annotate(a, labeler="external", external=np.zeros(shape))
    column = skip_cli.annotate(a, labeler="external", external=np.ones((120, 1)))
    assert column.key[30:].all()
    with pytest.raises(DataError, match="needs a mask"):
        skip_cli.annotate(a, labeler="external")
    with pytest.raises(DataError, match="episode 1: actions holds a non-finite"):
        skip_cli.annotate_many([(a, None, None), (bad, None, None)])


def test_empty_episode_gives_empty_labels() -> None:
    out = skip_cli.annotate(np.zeros((0, 3)))
    assert len(out) == 0 and out.segments.shape == (0, 2)


def test_relabel_chunks_shapes_and_errors() -> None:
    a, _, _ = demo(t=30, d=2)
    targets, mask = skip_cli.relabel_chunks(a, np.arange(1, 31), 4)
    assert targets.shape == (30, 4, 2) and mask.shape == (30, 4)
    np.testing.assert_array_equal(targets[0], a[1:5])
    assert not mask[-1].any()
    with pytest.raises(DataError, match="t_star has 2 frames"):
        skip_cli.relabel_chunks(a, [1, 2], 4)
    with pytest.raises(ParameterError, match="horizon must be non-negative"):
        skip_cli.relabel_chunks(a, np.arange(1, 31), -1)
    # An episode of no frames: NumPy reads the empty list as float64, still no bad index.
    targets, mask = skip_cli.relabel_chunks(np.ones((0, 2)), [], 4)
    assert targets.shape == (0, 4, 2) and mask.shape == (0, 4)
    bad = a.copy()
    bad[7, 1] = np.inf
    with pytest.raises(DataError, match=r"non-finite value .* at frame 7, column 1"):
        skip_cli.relabel_chunks(bad, np.arange(1, 31), 4)


episodes = st.integers(0, 150).flatmap(
    lambda t: st.tuples(
        arrays(np.float64, (t, 3), elements=st.floats(-3, 3)),
        arrays(np.float64, (t, 3), elements=st.floats(-1, 1)),
        arrays(np.float64, (t,), elements=st.sampled_from([0.0, 1.0])),
    )
)


@settings(max_examples=150, deadline=None)
@given(
    ep=episodes,
    window=st.integers(2, 40),
    q=st.floats(0, 1),
    labeler=st.sampled_from([lb for lb in skip_cli.LABELERS if lb != "external"]),
    horizon=st.integers(1, 12),
)
def test_label_invariants(
    ep: tuple[np.ndarray, np.ndarray, np.ndarray],
    window: int,
    q: float,
    labeler: str,
    horizon: int,
) -> None:
    a, p, g = ep
    t = len(a)
    out = skip_cli.annotate(a, p, g, window=window, q=q, labeler=labeler)
    for arr in (out.ratio, out.bend, out.keyframe, out.key, out.next_key_start, out.t_star):
        assert arr.shape == (t,)
    seg = out.segments
    assert np.all(seg[:, 0] <= seg[:, 1]) and np.all(seg >= 0) and np.all(seg < max(t, 1))
    assert np.all(seg[1:, 0] > seg[:-1, 1] + 1)
    assert np.all(out.t_star > np.arange(t))
    starts = set(seg[:, 0].tolist())
    for i in range(t):
        later = any(s > i for s in starts)
        if not out.key[i] and later:
            assert out.t_star[i] in starts
    targets, mask = skip_cli.relabel_chunks(a, out.t_star, horizon)
    k = out.t_star[:, None] + np.arange(horizon)[None, :]
    np.testing.assert_array_equal(mask, k <= t - 1)
    np.testing.assert_array_equal(targets[mask], a[k[mask]])
    assert not targets[~mask].any()


def test_the_quickstart_example_keys_the_grasp_and_the_place(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """examples/quickstart.py does what its docstring says: the key segments cover the
    jittery alignment and grasp and the place, and free space skips."""
    import runpy

    from tests.conftest import REPO

    example = runpy.run_path(str(REPO / "examples" / "quickstart.py"))
    actions, positions, gripper = example["episode"]()
    labels = skip_cli.annotate(actions, positions, gripper, window=16, q=0.75)
    s = np.linspace(0.0, 1.0, len(actions))
    align = np.flatnonzero((s > 0.45) & (s < 0.55))
    opens = int(np.flatnonzero(np.diff(gripper) < 0)[0]) + 1
    assert labels.key[align].all() and labels.key[opens - 3 : opens + 4].all()
    assert 0.1 < labels.key.mean() < 0.5
    example["main"]()
    out = capsys.readouterr().out
    assert f"key frames {int(labels.key.sum())}" in out and "key segment" in out


def test_import_skip_cli_reaches_its_submodules_on_first_use() -> None:
    """``import skip_cli`` then ``skip_cli.labels.open(...)``, as the README writes it; the
    submodules are imported only when used (``skip_cli.train`` would import torch)."""
    import subprocess
    import sys

    code = (
        "import sys, skip_cli\n"
        "assert 'skip_cli.labels' not in sys.modules and 'torch' not in sys.modules\n"
        "assert callable(skip_cli.labels.open) and callable(skip_cli.sources.open_source)\n"
        "assert {'labels', 'sources', 'train', 'annotate'} <= set(dir(skip_cli))\n"
        "assert 'torch' not in sys.modules\n"
        "try:\n"
        "    skip_cli.no_such_thing\n"
        "except AttributeError as e:\n"
        "    print(e)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "module 'skip_cli' has no attribute 'no_such_thing'"


def test_a_nan_in_a_signal_the_labels_do_not_read_is_no_error() -> None:
    """SPEC section 6: NaN or Inf in *used* signals is bad input."""
    a, p, g = demo()
    nan_p, nan_g = np.full_like(p, np.nan), np.full_like(g, np.nan)
    for kw in ({"labeler": "velocity"}, {"labeler": "random-stride"},
               {"use_bend": False, "use_keyframes": False}):  # fmt: skip
        got = skip_cli.annotate(a, nan_p, nan_g, **kw)
        want = skip_cli.annotate(a, **kw)
        np.testing.assert_array_equal(got.key, want.key)
        np.testing.assert_array_equal(got.t_star, want.t_star)
        (many,) = skip_cli.annotate_many([(a, nan_p, nan_g)], **kw)
        np.testing.assert_array_equal(many.key, want.key)
    with pytest.raises(DataError, match="positions holds a non-finite"):
        skip_cli.annotate(a, nan_p, g)
    with pytest.raises(DataError, match="gripper holds a non-finite"):
        skip_cli.annotate(a, p, nan_g, use_bend=False)
    got = skip_cli.annotate(a, p, nan_g, use_keyframes=False)
    np.testing.assert_array_equal(got.key, skip_cli.annotate(a, p, use_keyframes=False).key)
