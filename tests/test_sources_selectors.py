"""Selectors (SPEC section 7), episode selections (SPEC section 5) and the shared source rules."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from skip_cli.exceptions import DataError, ParameterError
from skip_cli.selectors import Columns, Selector, parse_dims, select_episodes
from skip_cli.sources import binary_like, natural_sorted


@pytest.mark.parametrize(
    ("text", "path", "columns"),
    [
        ("obs/robot0_eef_pos", "obs/robot0_eef_pos", None),
        ("data/state[0:2]", "data/state", Columns(start=0, stop=2)),
        ("actions[-1]", "actions", Columns(indices=(-1,))),
        ("action[6,13]", "action", Columns(indices=(6, 13))),
        ("/joint_states.position[0:7]", "/joint_states.position", Columns(start=0, stop=7)),
        ("observation.state", "observation.state", None),
        ("a[::2]", "a", Columns(step=2)),
        ("a[-3:]", "a", Columns(start=-3)),
        (" actions [ 1 , 2 ] ", "actions", Columns(indices=(1, 2))),
    ],
)
def test_parse(text: str, path: str, columns: Columns | None) -> None:
    sel = Selector.parse(text)
    assert sel.path == path
    assert sel.columns == columns
    assert Selector.parse(str(sel)) == sel


@pytest.mark.parametrize("text", ["", "a[", "a]", "[0]", "a[x]", "a[1:2:0]", "a[1][2]", "a[1.5]"])
def test_malformed_selectors_are_parameter_errors(text: str) -> None:
    with pytest.raises(ParameterError):
        Selector.parse(text)


def test_take_columns() -> None:
    x = np.arange(7 * 5, dtype=np.float64).reshape(7, 5)
    assert np.array_equal(Selector.parse("a[1:3]").take(x), x[:, 1:3])
    assert np.array_equal(Selector.parse("a[-1]").take(x), x[:, [4]])
    assert np.array_equal(Selector.parse("a[4,0]").take(x), x[:, [4, 0]])
    assert np.array_equal(Selector.parse("a").take(x), x)
    assert np.array_equal(Selector.parse("a[0]").take(np.arange(7.0)), np.arange(7.0).reshape(7, 1))


@pytest.mark.parametrize("text", ["a[5]", "a[-6]", "a[0:6]", "a[3:1]", "a[2,9]", "a[-7:]"])
def test_columns_out_of_range_are_refused(text: str) -> None:
    with pytest.raises(ValueError, match=r"out of range|no columns"):
        Selector.parse(text).take(np.zeros((3, 5)))


@given(
    width=st.integers(1, 12),
    start=st.one_of(st.none(), st.integers(-12, 12)),
    stop=st.one_of(st.none(), st.integers(-12, 12)),
    step=st.one_of(st.none(), st.integers(-3, 3).filter(lambda s: s != 0)),
)
def test_slices_match_numpy_or_are_refused(
    width: int, start: int | None, stop: int | None, step: int | None
) -> None:
    x = np.arange(4 * width).reshape(4, width)
    cols = Columns(start=start, stop=stop, step=step)
    in_range = all(b is None or -width <= b <= width for b in (start, stop))
    want = x[:, slice(start, stop, step)]
    if in_range and want.shape[1] > 0:
        assert np.array_equal(Selector("a", cols).take(x), want)
    else:
        with pytest.raises(ValueError):
            Selector("a", cols).take(x)


def test_parse_dims() -> None:
    assert parse_dims(None) is None
    assert parse_dims("0:3") == Columns(start=0, stop=3)
    assert parse_dims("[0,2]") == Columns(indices=(0, 2))
    with pytest.raises(ParameterError):
        parse_dims("x")


NAMES = ["demo_0", "demo_1", "demo_2", "demo_10", "3"]


def test_select_episodes() -> None:
    assert select_episodes(NAMES, None) == [0, 1, 2, 3, 4]
    assert select_episodes(NAMES, "demo_10") == [3]
    assert select_episodes(NAMES, "episode_3") == [3]
    assert select_episodes(NAMES, "1") == [1]
    assert select_episodes(NAMES, "3") == [4]  # an exact name match wins over the position
    assert select_episodes(NAMES, "1:3") == [1, 2]
    assert select_episodes(NAMES, ":2") == [0, 1]
    assert select_episodes(NAMES, "3:") == [3, 4]
    assert select_episodes(NAMES, "demo_10,0,0:2") == [0, 1, 3]  # source order, no repeats
    assert select_episodes(NAMES, "0:50") == [0, 1, 2, 3, 4]  # the end stops at the last
    assert select_episodes(NAMES, "3:9") == [3, 4]


def test_a_name_holding_a_comma_or_colon_is_found_whole() -> None:
    """SPEC section 5: an exact name match wins, before the text is read as a list or a
    range (MCAP files are often named after the time of day)."""
    names = ["run_00:29:46", "run_a,b", "run_a", "b"]
    assert select_episodes(names, "run_00:29:46") == [0]
    assert select_episodes(names, "run_a,b") == [1]
    assert select_episodes(names, "b,run_a") == [2, 3]  # no exact match: a list
    with pytest.raises(DataError, match="the labels store holds 4 episodes"):
        select_episodes(names, "7", holder="the labels store")


@pytest.mark.parametrize("spec", ["5", "episode_9", "5:9", "5:", "4:2", "demo_99", "-1", ","])
def test_select_episodes_refuses(spec: str) -> None:
    with pytest.raises((DataError, ParameterError)):
        select_episodes(NAMES, spec)


def test_binary_like_rule() -> None:
    t = np.arange(100)
    assert binary_like(np.where(t < 50, -1.0, 1.0))
    assert binary_like(np.where(t < 50, 0.0, 100.0))
    assert not binary_like(np.ones(100))  # constant: range not above 1e-6
    assert not binary_like(np.where(t < 50, 0.0, 5e-7))
    assert not binary_like(np.linspace(0.0, 1.0, 100))  # continuous
    mid = np.where(t < 50, 0.0, 1.0)
    mid[:5] = 0.5  # 95% at the ends: still binary-like
    assert binary_like(mid)
    mid[:6] = 0.5  # 94%: not
    assert not binary_like(mid)
    edge = np.where(t < 50, 0.0, 1.0)
    edge[:10] = 0.05  # within 5% of the range from the min counts as the min
    assert binary_like(edge)


def binary_parts() -> list[np.ndarray]:
    t = np.arange(100)
    mid = np.where(t < 50, 0.0, 1.0)
    mid[:5] = 0.5
    mid6 = mid.copy()
    mid6[:6] = 0.5
    edge = np.where(t < 50, 0.0, 1.0)
    edge[:10] = 0.05
    nan = np.where(t < 50, -1.0, 1.0)
    nan[3] = np.nan
    inf = np.where(t < 50, -1.0, 1.0)
    inf[7] = np.inf
    rng = np.random.default_rng(0)
    return [
        np.where(t < 50, -1.0, 1.0),
        np.ones(100),
        np.where(t < 50, 0.0, 5e-7),
        np.linspace(0.0, 1.0, 100),
        mid,
        mid6,
        edge,
        nan,
        inf,
        np.array([2.0]),
        rng.choice([0.0, 0.08], 57).astype(np.float32),
        *(np.where(rng.random(n) < 0.5, -1.0, 1.0) + rng.normal(0, s, n)
          for n, s in ((30, 0.01), (40, 0.2), (200, 0.04))),
    ]  # fmt: skip


def test_binary_like_many_is_binary_like_part_by_part() -> None:
    from skip_cli.sources.base import binary_like_many

    parts = binary_parts()
    starts = np.cumsum([0] + [len(p) for p in parts[:-1]])
    got = binary_like_many(np.concatenate([p.astype(np.float64) for p in parts]), starts)
    want = [binary_like(p) for p in parts]
    assert got.tolist() == want
    assert want[:9] == [True, False, False, False, True, False, True, False, False]
    assert want[9:] == [False, True, True, False, False]


@pytest.mark.parametrize("starts", [[0, 5, 3], [0, 101], [-1, 4]])
def test_binary_like_many_refuses_bad_parts(starts: list[int]) -> None:
    from skip_cli.sources.base import binary_like_many

    with pytest.raises(DataError, match="part starts"):
        binary_like_many(np.zeros(100), np.array(starts))


def test_natural_order() -> None:
    assert natural_sorted(["demo_10", "demo_2", "demo_0", "demo_1"]) == [
        "demo_0",
        "demo_1",
        "demo_2",
        "demo_10",
    ]
    assert natural_sorted(["episode_10", "episode_9", "a"]) == ["a", "episode_9", "episode_10"]


def test_natural_order_of_odd_digits_and_tied_names() -> None:
    """A superscript digit is a digit to str.isdigit but no number to int(): a traceback
    for a file named episode_1²3; names of one natural key kept the listing's order."""
    from skip_cli.sources.base import natural_sorted

    assert natural_sorted(["episode_10", "episode_1²3", "episode_2"]) == [
        "episode_1²3",
        "episode_2",
        "episode_10",
    ]
    assert natural_sorted(["episode_1", "episode_01"]) == natural_sorted(
        ["episode_01", "episode_1"]
    )


def test_an_unknown_episode_name_lists_the_episodes_cut_short() -> None:
    """The line said only that the name was unknown; it now shows what there is."""
    names = [f"demo_{i}" for i in range(10)]
    with pytest.raises(DataError) as raised:
        select_episodes(names, "demo_x")
    assert str(raised.value).endswith(
        "; the source holds 10: 'demo_0', 'demo_1', 'demo_2', 'demo_3', ..., 'demo_9'"
    )
    with pytest.raises(DataError, match=r"; the labels store holds 2: 'a', 'b\\ny'$"):
        select_episodes(["a", "b\ny"], "c", holder="the labels store")  # quoted: one line
    with pytest.raises(DataError, match=r"0:50\); the source holds 0$"):
        select_episodes([], "c")
