"""MCAP recordings (SPEC section 7): ROS 2 CDR, JSON and protobuf messages, flattening,
field paths, the default action topic, alignment to action times, folders and bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from fixtures.make_fixtures_lerobot_mcap import (
    EPISODES,
    make_arrays,
    make_bad,
    make_fixtures,
    write_json,
    write_ros2,
)
from skip_cli import labels
from skip_cli.commands.annotate import app
from skip_cli.exceptions import ParameterError
from skip_cli.selectors import Columns, Selector, split_topic
from skip_cli.sources import KeySelection, SourceError, detect, open_source
from skip_cli.sources.mcap import MCAP_MAGIC, McapSource
from tests.conftest import DATA, need

LBX = DATA / "lbx-franka-teach-mcap"
LABEL_ARRAYS = ("key", "ratio", "bend", "keyframe", "next_key_start", "t_star", "segments")
EEF = {"ros2": "/eef_pose[0:3]", "json": "/robot_state.ee_pose[0:3]", "protobuf": "/eef_pose[0:3]"}


@pytest.fixture(scope="module")
def fx(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return make_fixtures(tmp_path_factory.mktemp("mcap_fixtures"))


@pytest.fixture(scope="module")
def reference(fx: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> labels.Labels:
    return annotate(fx["reference"], tmp_path_factory.mktemp("ref") / "ref.zarr")


def annotate(source: Path, out: Path, *args: str) -> labels.Labels:
    result = CliRunner().invoke(
        app, [str(source), "--out", str(out), "--quiet", "--workers", "1", *args]
    )
    assert result.exit_code == 0, result.output
    return labels.open(out)


def refused(source: Path, out: Path, *args: str, names: tuple[str, ...]) -> str:
    """The CLI refuses ``source`` with one line holding ``names``, exit 2, nothing written."""
    result = CliRunner().invoke(app, [str(source), "--out", str(out), "--workers", "1", *args])
    assert result.exit_code == 2, result.output
    line = result.stderr.strip()
    assert "\n" not in line and line.startswith("skip-annotate: error: "), line
    assert "Traceback" not in result.stderr
    for name in names:
        assert name in line, (name, line)
    assert not out.exists()
    return line


def same_labels(a: labels.Labels, b: labels.Labels) -> None:
    assert len(a.names) == len(b.names)
    for x, y in zip(a, b, strict=True):
        for arr in LABEL_ARRAYS:
            np.testing.assert_array_equal(getattr(y, arr), getattr(x, arr), err_msg=arr)
        assert y.threshold == x.threshold


# -- selectors ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "path", "columns"),
    [
        ("/eef_pose[0:3]", "/eef_pose", Columns(start=0, stop=3)),
        ("/action[-1]", "/action", Columns(indices=(-1,))),
        ("/robot_state.ee_pose[0:3]", "/robot_state.ee_pose", Columns(start=0, stop=3)),
        ("/tf.transforms.0.transform.translation", "/tf.transforms.0.transform.translation", None),
    ],
)
def test_mcap_selectors_parse(text: str, path: str, columns: Columns | None) -> None:
    sel = Selector.parse(text)
    assert (sel.path, sel.columns) == (path, columns)
    assert Selector.parse(str(sel)) == sel


def test_split_topic() -> None:
    topics = ["/robot_state", "/robot", "/a", "/a.b", "/action"]
    assert split_topic("/robot_state.ee_pose", topics) == ("/robot_state", ("ee_pose",))
    assert split_topic("/robot", topics) == ("/robot", ())
    assert split_topic("/a.b.c", topics) == ("/a.b", ("c",))  # the longest topic wins
    assert split_topic("/a.c", topics) == ("/a", ("c",))
    assert split_topic("action", topics) == ("/action", ())
    # A topic spelled as written wins over one reached by adding the leading '/'.
    assert split_topic("action", ["action", "/action"]) == ("action", ())
    assert split_topic("/action", ["action", "/action"]) == ("/action", ())
    assert split_topic("/tf.transforms.0.x", ["/tf"]) == ("/tf", ("transforms", "0", "x"))
    assert split_topic("/missing", topics) is None
    assert split_topic("/robot_states", topics) is None  # a prefix is not a topic
    for bad in ("/a..b", "/a."):
        with pytest.raises(ParameterError):
            split_topic(bad, topics)


# -- reading and flattening ---------------------------------------------------------------


@pytest.mark.parametrize("kind", ["ros2", "json", "protobuf"])
def test_folder_is_one_episode_per_file_in_natural_order(kind: str, fx: dict[str, Path]) -> None:
    assert detect(fx[kind]) is McapSource
    assert detect(fx[kind] / "run_10.mcap") is McapSource
    arrays = make_arrays()
    with open_source(fx[kind]) as src:
        assert src.format == "mcap"
        assert src.episodes() == [stem for _, stem, _ in EPISODES]  # run_2 before run_10
        for i, ep in enumerate(arrays):
            sig = src.read(i, KeySelection.parse(eef=EEF[kind]))
            np.testing.assert_array_equal(sig.actions, ep["actions"])
            # Aligned by "latest at or before": the pose logged 3 ms after an action (the
            # next frame's) is never taken.
            np.testing.assert_array_equal(sig.positions, ep["eef"])
            assert sig.keys == {"actions": "/action", "eef": EEF[kind], "gripper": "/action[-1]"}
            np.testing.assert_array_equal(sig.gripper, ep["actions"][:, -1:])
            assert src.frames(i) == len(ep["actions"])


def test_ros2_well_known_types(fx: dict[str, Path]) -> None:
    ep = make_arrays()[0]
    with open_source(fx["ros2"] / "run_1.mcap") as src:
        assert src.episodes() == ["run_1"]
        assert src.keys(0) == ["/action", "/eef_pose", "/joint_states"]
        pose = src.read_array(0, "/eef_pose")  # PoseStamped: xyz then xyzw, header left out
        assert pose is not None and pose.shape == (len(ep["eef"]), 7)
        np.testing.assert_array_equal(pose[:, :3], ep["eef"])
        np.testing.assert_array_equal(pose[:, 3:], np.tile([0.0, 0.0, 0.0, 1.0], (len(pose), 1)))
        joints = src.read_array(0, "/joint_states")  # JointState: position only
        np.testing.assert_array_equal(joints, ep["actions"])
        action = src.read_array(0, "/action")  # Float64MultiArray: data, not the layout
        np.testing.assert_array_equal(action, ep["actions"])
        # Field paths select inside a message, numbers index lists.
        np.testing.assert_array_equal(src.read_array(0, "/eef_pose.pose.position"), ep["eef"])
        z = src.read_array(0, "/eef_pose.pose.position.z")
        np.testing.assert_array_equal(z, ep["eef"][:, 2:3])
        size = src.read_array(0, "/action.layout.dim.0.size")
        assert size is not None and set(size.reshape(-1).tolist()) == {7.0}
        stamp = src.read_array(0, "/joint_states.header.stamp")  # selected: kept
        assert stamp is not None and stamp.shape == (len(ep["actions"]), 2)


def test_json_numeric_leaves_in_document_order(fx: dict[str, Path]) -> None:
    ep = make_arrays()[1]
    with open_source(fx["json"] / "run_2.mcap") as src:
        # {"timestamp", "ee_pose": [7], "mode": "teleop", "ok": true}: time, strings and
        # booleans are not signals.
        state = src.read_array(0, "/robot_state")
        assert state is not None and state.shape == (len(ep["eef"]), 7)
        np.testing.assert_array_equal(state[:, :3], ep["eef"])
        np.testing.assert_array_equal(src.read_array(0, "/action"), ep["actions"])
        sec = src.read_array(0, "/action.timestamp.sec")
        assert sec is not None and sec.shape == (len(ep["actions"]), 1)


def test_protobuf_numeric_fields_in_field_number_order(fx: dict[str, Path]) -> None:
    ep = make_arrays()[2]
    with open_source(fx["protobuf"] / "run_10.mcap") as src:
        # skip.Action declares gripper (3) before arm (2); header, a string and a bool are out.
        np.testing.assert_array_equal(src.read_array(0, "/action"), ep["actions"])
        np.testing.assert_array_equal(src.read_array(0, "/action.gripper"), ep["actions"][:, 6:])
        pose = src.read_array(0, "/eef_pose")
        assert pose is not None and pose.shape == (len(ep["eef"]), 7)
        np.testing.assert_array_equal(src.read_array(0, "/eef_pose.position"), ep["eef"])


@pytest.mark.parametrize("kind", ["ros2", "json", "protobuf"])
def test_labels_equal_the_hdf5_fixtures(
    kind: str, fx: dict[str, Path], reference: labels.Labels, tmp_path: Path
) -> None:
    got = annotate(fx[kind], tmp_path / "got.zarr", "--eef", EEF[kind])
    assert got.names == [stem for _, stem, _ in EPISODES]
    assert got.keys["actions"] == "/action" and got.keys["gripper"] == "/action[-1]"
    same_labels(reference, got)


def test_joint_state_actions_and_explicit_gripper(
    fx: dict[str, Path], reference: labels.Labels, tmp_path: Path
) -> None:
    got = annotate(
        fx["ros2"],
        tmp_path / "js.zarr",
        "--actions",
        "/joint_states",
        "--eef",
        "/eef_pose.pose.position",
        "--gripper",
        "/action[-1]",
    )
    assert got.keys["gripper"] == "/action[-1]"
    same_labels(reference, got)


def test_missing_field_lists_the_fields(fx: dict[str, Path]) -> None:
    with (
        open_source(fx["ros2"]) as src,
        pytest.raises(SourceError, match=r"no field 'nope' \(fields: header, pose\)"),
    ):
        src.read(0, KeySelection.parse(eef="/eef_pose.nope"))


def test_several_action_topics_must_be_chosen(tmp_path: Path) -> None:
    ep = make_arrays()[0]
    write_ros2(tmp_path / "a.mcap", ep, action_topic="/teleop/action")
    with McapSource(tmp_path / "a.mcap") as src:
        assert isinstance(src, McapSource)
        assert src.action_topic(0) == "/teleop/action"
    write_ros2(tmp_path / "b.mcap", ep, action_topic="/left_actions")
    with McapSource(tmp_path / "b.mcap") as src:
        assert isinstance(src, McapSource)
        assert src.action_topic(0) == "/left_actions"


# -- bad input ----------------------------------------------------------------------------


def test_no_action_topic_lists_the_topics(tmp_path: Path) -> None:
    src = make_bad(tmp_path / "noaction.mcap", "mcap_no_action_topic")
    refused(src, tmp_path / "o.zarr", names=("noaction.mcap", "no action topic", "/command, "
                                             "/eef_pose, /joint_states", "--actions"))  # fmt: skip


def test_topic_with_no_message_before_the_first_action(tmp_path: Path) -> None:
    src = make_bad(tmp_path / "late.mcap", "mcap_late_topic")
    refused(
        src,
        tmp_path / "o.zarr",
        "--eef",
        "/eef_pose[0:3]",
        names=("late.mcap", "episode late", "/eef_pose", "at or before the first action"),
    )


def test_unknown_message_encoding(tmp_path: Path) -> None:
    src = make_bad(tmp_path / "cbor.mcap", "mcap_unknown_encoding")
    refused(src, tmp_path / "o.zarr", names=("cbor.mcap", "/action", "unknown message encoding"))


def test_truncated_mcap(tmp_path: Path) -> None:
    src = make_bad(tmp_path / "cut.mcap", "mcap_truncated")
    refused(src, tmp_path / "o.zarr", names=("cut.mcap", "truncated"))


def test_folder_with_a_different_action_topic_names_the_file(tmp_path: Path) -> None:
    src = make_bad(tmp_path / "mixed", "mcap_folder_topics")
    refused(src, tmp_path / "o.zarr", names=("run_2.mcap", "/actions", "/action", "same topics"))


def test_folder_file_lacking_a_selected_topic_names_the_file(tmp_path: Path) -> None:
    arrays = make_arrays()
    folder = tmp_path / "mixed"
    folder.mkdir()
    write_ros2(folder / "run_1.mcap", arrays[0])
    write_json(folder / "run_2.mcap", arrays[1])
    refused(folder, tmp_path / "o.zarr", "--eef", "/eef_pose[0:3]",
            names=("run_2.mcap", "lacks topic /eef_pose", "run_1.mcap"))  # fmt: skip
    # The same /action topic with another schema is a difference too.
    refused(folder, tmp_path / "o2.zarr", names=("run_2.mcap", "/action", "fixture.Action"))


def _json_channel(writer: Any, topic: str, schema: str = "fixture.Action") -> int:
    """A JSON channel of ``topic`` under a schema of that name, on an MCAP ``writer``."""
    return int(
        writer.register_channel(topic, "json", writer.register_schema(schema, "jsonschema", b"{}"))
    )


def _json_actions(path: Path, messages: list[str]) -> Path:
    """An MCAP file whose JSON /action topic holds ``messages`` (raw JSON texts)."""
    from mcap.writer import Writer

    with path.open("wb") as f:
        writer = Writer(f)
        writer.start()
        channel = _json_channel(writer, "/action")
        for k, text in enumerate(messages):
            writer.add_message(channel, k, text.encode(), k)
        writer.finish()  # type: ignore[no-untyped-call]
    return path


def test_a_uint8_multi_array_gives_its_numbers(tmp_path: Path) -> None:
    """mcap_ros2 decodes uint8[] as bytes, which were skipped as an image even where the
    well-known rule (std_msgs/UInt8MultiArray: data) or a field path chose them."""
    from mcap_ros2.writer import Writer

    from fixtures.make_fixtures_lerobot_mcap import FLOAT64_MULTI_ARRAY_DEF

    rows = (np.arange(40 * 3).reshape(40, 3) * 7 % 251).astype(np.uint8)
    path = tmp_path / "u8.mcap"
    with path.open("wb") as f, Writer(f) as writer:
        u8 = writer.register_msgdef(
            "std_msgs/msg/UInt8MultiArray", FLOAT64_MULTI_ARRAY_DEF.replace("float64[]", "uint8[]")
        )
        for k, row in enumerate(rows):
            layout = {"dim": [], "data_offset": 0}
            writer.write_message("/action", u8, {"layout": layout, "data": row.tobytes()},
                                 log_time=k, publish_time=k)  # fmt: skip
    with open_source(path) as src:
        for key in ("/action", "/action.data"):
            np.testing.assert_array_equal(src.read_array(0, key), rows.astype(np.float64))


def _json_poses(path: Path, schema: str, stamped: bool, y: list[float | None]) -> Path:
    """An MCAP file of 30 JSON /action messages and as many /ee poses under ``schema``
    (``stamped``: in a PoseStamped's ``pose``, beside a header), keys sorted: position
    x = 1 + k, ``y[k]``, z = 3, orientation (0.1, 0.2, 0.3, 0.9)."""
    from mcap.writer import Writer

    with path.open("wb") as f:
        writer = Writer(f)
        writer.start()
        action = _json_channel(writer, "/action")
        ee = _json_channel(writer, "/ee", schema)
        for k in range(30):
            pose = {"position": {"x": 1.0 + k, "y": y[k], "z": 3.0},
                    "orientation": {"x": 0.1, "y": 0.2, "z": 0.3, "w": 0.9}}  # fmt: skip
            message = {"header": {"frame_id": "w"}, "pose": pose} if stamped else pose
            writer.add_message(ee, k, json.dumps(message, sort_keys=True).encode(), k)
            writer.add_message(action, k, json.dumps({"data": [k, 0.0]}).encode(), k)
        writer.finish()  # type: ignore[no-untyped-call]
    return path


def test_a_json_pose_is_position_then_orientation_in_any_key_order(tmp_path: Path) -> None:
    """JSON keeps no definition order: sorted keys put the orientation first, and
    /ee[0:3] took a quaternion for the position."""
    path = _json_poses(tmp_path / "pose.mcap", "geometry_msgs/PoseStamped", True, [2.0] * 30)
    with open_source(path) as src:
        got = src.read_array(0, "/ee")
    assert got is not None
    position = np.stack([1.0 + np.arange(30), np.full(30, 2.0), np.full(30, 3.0)], axis=1)
    np.testing.assert_array_equal(got[:, :3], position)
    np.testing.assert_array_equal(got[:, 3:], np.tile([0.1, 0.2, 0.3, 0.9], (30, 1)))


def test_a_json_pose_with_a_null_is_non_finite(tmp_path: Path) -> None:
    """A pose's seven values are fixed: a null one is NaN, refused as non-finite."""
    y: list[float | None] = [2.0] * 30
    y[4] = None
    path = _json_poses(tmp_path / "pose.mcap", "geometry_msgs/Pose", False, y)
    refused(path, tmp_path / "o.zarr", "--eef", "/ee",
            names=("pose.mcap", "/ee", "non-finite", "frame 4"))  # fmt: skip


def test_a_summary_without_channel_records_is_read_in_one_pass(tmp_path: Path) -> None:
    """Valid MCAP whose summary has chunk indexes but repeats no channels (a writer's
    option): its topics were "none", and mcap's seeking reader fails on it."""
    from mcap.writer import Writer

    rows = [[np.sin(k / 5), np.cos(k / 7), float(k > 20)] for k in range(60)]
    got = {}
    for repeat in (True, False):
        path = tmp_path / f"repeat_{repeat}.mcap"
        with path.open("wb") as f:
            writer = Writer(f, repeat_channels=repeat, repeat_schemas=repeat)
            writer.start()
            channel = _json_channel(writer, "/action")
            for k, row in enumerate(rows):
                writer.add_message(channel, k, json.dumps({"data": row}).encode(), k)
            writer.finish()  # type: ignore[no-untyped-call]
        with open_source(path) as src:
            assert src.keys(0) == ["/action"]
            got[repeat] = src.read(0).actions
    np.testing.assert_array_equal(got[False], got[True])
    np.testing.assert_array_equal(got[True], np.asarray(rows))


def test_messages_of_varying_width_are_refused(tmp_path: Path) -> None:
    rows = ([0.0, 1.0], [0.5, 1.0], [0.5, 1.0, 2.0])
    path = _json_actions(tmp_path / "ragged.mcap", [json.dumps({"data": r}) for r in rows])
    refused(path, tmp_path / "o.zarr", names=("ragged.mcap", "/action", "2 at message 0",
                                               "3 at message 2"))  # fmt: skip


def test_a_json_null_is_no_number(tmp_path: Path) -> None:
    """SPEC section 7 takes a JSON message's numeric leaves: a field null in every message
    is left out, as a string or a boolean is (a null was NaN, and refused the episode)."""
    rows = [[np.sin(k / 5), np.cos(k / 7), float(k > 20)] for k in range(40)]
    texts = [json.dumps({"n": None, "v": [r[0], {"q": r[1]}], "s": "x", "ok": True, "g": r[2]})
             for r in rows]  # fmt: skip
    path = _json_actions(tmp_path / "nulls.mcap", texts)
    with open_source(path) as src:
        np.testing.assert_array_equal(src.read_array(0, "/action"), np.asarray(rows))
    # A null where other messages hold a number is NaN: refused. Left out, it shifted the
    # message's later values into other columns, and nulls in turn gave a mixture, exit 0.
    turns = [json.dumps({"x": None if k % 2 else k, "y": 100.0 + k if k % 2 else None})
             for k in range(40)]  # fmt: skip
    for name, messages in (("dropout", [*texts[:7], texts[7].replace('"g": 0.0', '"g": null'),
                                        *texts[8:]]), ("turns", turns)):  # fmt: skip
        path = _json_actions(tmp_path / f"{name}.mcap", messages)
        refused(path, tmp_path / "o.zarr", names=(f"{name}.mcap", "/action", "non-finite"))
    # Every message null: no numbers at all.
    path = _json_actions(tmp_path / "void.mcap", ['{"a": null, "b": [null]}'] * 30)
    refused(path, tmp_path / "o.zarr", names=("void.mcap", "the messages hold no numbers"))


def test_a_json_integer_past_the_float_range_is_one_line(tmp_path: Path) -> None:
    big = "1" + "0" * 400
    path = _json_actions(
        tmp_path / "big.mcap", ['{"data": [0.0, 1.0]}', f'{{"data": [5.0, {big}]}}']
    )
    refused(path, tmp_path / "o.zarr", names=("big.mcap", "/action", "cannot read as numbers"))


def test_a_topic_without_messages_is_an_empty_episode(tmp_path: Path) -> None:
    path = _json_actions(tmp_path / "silent.mcap", [])
    refused(path, tmp_path / "o.zarr", names=("silent.mcap", "/action", "empty (no frames)"))


def _two_channels(path: Path, second: tuple[str, str]) -> Path:
    """An MCAP file whose /action topic is on two channels, 30 JSON messages each,
    interleaved in time; ``second`` is the second channel's (encoding, schema name)."""
    from mcap.writer import Writer

    with path.open("wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("fixture.Action", "jsonschema", b"{}")
        other = writer.register_schema(second[1], "jsonschema", b"{}")
        a = writer.register_channel("/action", "json", schema)
        b = writer.register_channel("/action", second[0], other)
        for k in range(60):
            text = json.dumps({"data": [np.sin(k / 7), np.cos(k / 5), float(k > 30)]})
            writer.add_message(a if k % 2 else b, k, text.encode(), k)
        writer.finish()  # type: ignore[no-untyped-call]
    return path


def test_a_topic_on_two_channels_counts_both(tmp_path: Path) -> None:
    """Every message of the topic is read, from all its channels: the frame count (which
    places --external masks) counts all of them too (it counted the last channel's)."""
    path = _two_channels(tmp_path / "two.mcap", ("json", "fixture.Action"))
    with open_source(path) as src:
        assert src.frames(0) == 60 == src.read(0).frames
    mask = tmp_path / "mask.npy"
    np.save(mask, (np.arange(60) % 10 < 3).astype(np.float64))
    got = annotate(path, tmp_path / "o.zarr", "--labeler", "external", "--external", str(mask))
    np.testing.assert_array_equal(got.episode(0).key[12:], (np.arange(60) % 10 < 3)[12:])


def test_a_topic_on_channels_that_decode_differently_is_refused(tmp_path: Path) -> None:
    path = _two_channels(tmp_path / "mixed.mcap", ("json", "fixture.Other"))
    refused(path, tmp_path / "o.zarr", names=("mixed.mcap", "key /action", "different"))


def test_a_mixed_topic_nobody_reads_is_no_error(tmp_path: Path) -> None:
    """Only the topics read must decode alike: a /diagnostics topic on two schemas beside
    the actions leaves the file readable, until it is selected."""
    from mcap.writer import Writer

    path = tmp_path / "diag.mcap"
    with path.open("wb") as f:
        writer = Writer(f)
        writer.start()
        action = _json_channel(writer, "/action")
        diag = [_json_channel(writer, "/diagnostics", name) for name in ("diag.A", "diag.B")]
        for k in range(60):
            text = json.dumps({"data": [np.sin(k / 7), np.cos(k / 5), 0.0, 1.0]})
            writer.add_message(action, 2 * k, text.encode(), 2 * k)
            writer.add_message(diag[k % 2], 2 * k, text.encode(), 2 * k)
        writer.finish()  # type: ignore[no-untyped-call]
    assert len(annotate(path, tmp_path / "ok.zarr").episode(0).key) == 60
    refused(path, tmp_path / "o.zarr", "--eef", "/diagnostics.data[0:3]",
            names=("diag.mcap", "key /diagnostics", "different", "diag.A", "diag.B"))  # fmt: skip


# -- the real Labelbox recordings -----------------------------------------------------------


def test_labelbox_recordings_give_labels(tmp_path: Path) -> None:
    """Near-empty recordings (3-5 frames of all-zero /action, JSON): read and labeled. With no
    motion the spectrum is flat, so every frame past the first is key and nothing is skipped:
    the conservative answer (imitate everything) rather than an error."""
    need(LBX)
    store = annotate(LBX, tmp_path / "lbx.zarr")
    assert store.names == sorted(p.stem for p in LBX.glob("*.mcap"))
    assert [ep.frames for ep in store] == [5, 4, 4, 3]
    assert store.keys == {"actions": "/action", "eef": None, "gripper": None, "dims": None}
    for ep in store:
        assert ep.threshold == 0.0
        assert ep.key[1:].all()
        assert len(ep.segments) == 1 and ep.segments[0][1] == ep.frames - 1
        assert (ep.t_star > np.arange(ep.frames)).all()


def test_labelbox_topics_and_field_paths() -> None:
    need(LBX)
    with open_source(LBX) as src:
        # Two of the four files also hold /tf_static: topics no selector uses may differ.
        assert {"/action", "/joint_states", "/robot_state", "/tf"} <= set(src.keys(0))
        assert any("/tf_static" in src.keys(i) for i in range(len(src.episodes())))
        for i in range(len(src.episodes())):
            sig = src.read(
                i,
                KeySelection.parse(
                    eef="/robot_state.cartesian_position[0:3]", gripper="/joint_states[-1]"
                ),
            )
            assert sig.actions.shape == (src.frames(i), 7) and not sig.actions.any()
            assert sig.positions is not None
            np.testing.assert_array_equal(sig.positions, np.tile([0.4, 0.0, 0.3], (sig.frames, 1)))
            assert sig.gripper is not None and sig.gripper.shape == (sig.frames, 1)
        tf = src.read_array(0, "/tf.transforms.0.transform.rotation")
        assert tf is not None and tf.shape[1] == 4


def test_labelbox_copy_without_action_topic_is_refused(tmp_path: Path) -> None:
    """A recording from which /action was left out: the error lists the topics it has."""
    need(LBX)
    first = sorted(LBX.glob("*.mcap"))[0]
    shutil.copy(first, tmp_path / first.name)
    line = refused(
        tmp_path / first.name,
        tmp_path / "o.zarr",
        "--actions",
        "/commands",
        names=(first.name, "/commands", "no such array"),
    )
    assert "/joint_states" in line


def test_frame_times_of_the_episode_just_read_decode_nothing_again(
    fx: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    """skip-view reads an episode, then asks for its time axis: the action messages' log
    times come from that read, not from a second pass over the file."""
    cold = McapSource(fx["ros2"]).frame_times(1)
    assert cold is not None and len(cold) > 1
    passes: list[list[str]] = []
    load = McapSource._load

    def counting(self: McapSource, episode: int, keys: list[str]) -> None:
        if any((episode, k) not in self._series for k in keys):
            passes.append(list(keys))  # a pass over the file's messages
        load(self, episode, keys)

    monkeypatch.setattr(McapSource, "_load", counting)
    src = McapSource(fx["ros2"])
    frames = src.read(1).frames
    assert len(passes) == 1
    np.testing.assert_array_equal(src.frame_times(1), cold)
    assert len(passes) == 1, "frame_times read the file again"
    assert len(cold) == frames
    # Another episode's times are read as before.
    other = src.frame_times(0)
    assert other is not None and len(passes) == 2


def _json_mcap(path: Path, frames: int = 40, schema: tuple[str, bytes] | None = None) -> Path:
    """One episode of JSON ``/action`` messages in uncompressed chunks (or, with ``schema``,
    of a channel of that ``ros2msg`` schema)."""
    from mcap.writer import CompressionType, Writer

    with path.open("wb") as f:
        writer = Writer(f, compression=CompressionType.NONE)
        writer.start(profile="", library="skip-cli tests")
        if schema is None:
            sid = writer.register_schema("t.Action", "jsonschema", b'{"type": "object"}')
            channel = writer.register_channel("/action", "json", sid)
        else:
            sid = writer.register_schema(schema[0], "ros2msg", schema[1])
            channel = writer.register_channel("/action", "cdr", sid)
        for k in range(frames):
            t = 1_000_000_000 + k * 50_000_000
            data = json.dumps({"data": [0.25 * k, 0.5 + k, 1.75]}).encode()
            writer.add_message(channel, t, data, t)
        writer.finish()  # type: ignore[no-untyped-call]
    return path


def test_a_byte_flipped_in_an_uncompressed_chunk_is_refused(tmp_path: Path) -> None:
    """The chunks' CRCs are checked: a changed digit was read as data (exit 0)."""
    src = _json_mcap(tmp_path / "flip.mcap")
    data = src.read_bytes()
    at = data.index(b'"data": [0.75')
    src.write_bytes(data[:at] + b'"data": [0.85' + data[at + len(b'"data": [0.75') :])
    refused(
        src,
        tmp_path / "o.zarr",
        names=("flip.mcap", "truncated or damaged", "crc validation failed"),
    )


def test_a_summary_that_miscounts_the_messages_is_refused(tmp_path: Path) -> None:
    """The frame count (where --external masks fall) comes from the summary's statistics:
    one that disagrees with the messages is a damaged file, not a count to trust."""
    src = _json_mcap(tmp_path / "count.mcap")
    with McapSource(src) as source:
        assert source.frames(0) == 40
        source.topics(0)["/action"].messages = 65  # as a damaged Statistics record says
        with pytest.raises(
            SourceError, match="counts 65 messages of topic /action, the file holds 40"
        ):
            source.read(0)


def test_statistics_without_channel_counts_are_no_count(tmp_path: Path) -> None:
    """The MCAP spec: an empty channel_message_counts map means the statistic is not
    available; it was taken as 0 messages a channel, and the file refused as damaged."""
    from mcap.writer import CompressionType, Writer

    src = tmp_path / "nocounts.mcap"
    with src.open("wb") as f:
        writer = Writer(f, compression=CompressionType.NONE)
        writer.start(profile="", library="skip-cli tests")
        sid = writer.register_schema("t.Action", "jsonschema", b'{"type": "object"}')
        channel = writer.register_channel("/action", "json", sid)
        for k in range(30):
            t = 1_000_000_000 + k * 50_000_000
            writer.add_message(channel, t, json.dumps({"data": [0.1 * k, k]}).encode(), t)
        writer._Writer__statistics.channel_message_counts.clear()  # type: ignore[attr-defined]
        writer.finish()  # type: ignore[no-untyped-call]
    with McapSource(src) as source:
        assert source.topics(0)["/action"].messages is None
        assert source.read(0).frames == 30


def test_a_schema_the_ros2_parser_rejects_is_one_line(tmp_path: Path) -> None:
    """mcap_ros2's parser printed two lines of its own before the error."""
    src = _json_mcap(tmp_path / "schema.mcap", schema=("pkg/Vec", b"float64[ v\n$$$ ???"))
    line = refused(src, tmp_path / "o.zarr", names=("schema.mcap", "cannot parse schema"))
    assert "Error processing" not in line


@pytest.mark.parametrize(
    ("content", "says"),
    [(b"just text, named .mcap", "not an MCAP file"), (MCAP_MAGIC, "truncated MCAP")],
)
def test_a_file_that_is_no_complete_mcap_says_which(
    content: bytes, says: str, tmp_path: Path
) -> None:
    src = tmp_path / "x.mcap"
    src.write_bytes(content)
    refused(src, tmp_path / "o.zarr", names=("x.mcap", says))
