"""``skip-view EPISODE...``: show labeled episodes in Rerun (issue 5; SPEC sections 5 and 6).

The recording and its blueprint are built by :mod:`skip_cli.view`; this command picks the
episodes, checks the labels' source, and sends the recordings to the native viewer (the
default), a ``.rrd`` file (``--save``), the web viewer (``--web``) or a running viewer
(``--connect``). Rerun is imported only once the command runs, so ``--help`` is instant.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from skip_cli._interrupt import sigterm_as_sigint, stopped
from skip_cli.commands import fail, new_app
from skip_cli.options import OverwriteOption

if TYPE_CHECKING:
    import socket

    import rerun as rr
    import rerun.blueprint as rrb

    from skip_cli.labels import Labels
    from skip_cli.view import EpisodeData

COMMAND = "skip-view"
GRPC_PORT = 9876
WEB_PORT = 9090
FLUSH_S = 120.0
"""The longest wait for a viewer to take the recordings."""
HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"

app = new_app(COMMAND)


@dataclass(frozen=True)
class Options:
    """The command line, parsed."""

    episodes: list[str]
    all: bool
    labels: Path
    source: str | None
    save: Path | None
    web: bool
    connect: str | None
    strict: bool
    overwrite: bool

    @property
    def mode(self) -> str:
        """``save``, ``web``, ``connect`` or ``spawn`` (the native viewer)."""
        if self.save is not None:
            return "save"
        if self.web:
            return "web"
        if self.connect is not None:
            return "connect"
        return "spawn"


@app.command(
    help="Show labeled episodes in Rerun: the key segments, where each skip frame jumps, "
    "over the robot's trajectory, cameras and actions."
)
def view(
    episodes: Annotated[
        list[str] | None,
        typer.Argument(
            help="Episodes: a name in the labels (demo_12), or 0-based positions in the "
            "source's order as skip-annotate's --episodes takes them (episode_N or N, a "
            "range A:B), or a comma list of these.",
            metavar="EPISODE...",
            show_default=False,
        ),
    ] = None,
    all_: Annotated[bool, typer.Option("--all", help="Show every episode of the labels.")] = False,
    labels: Annotated[Path, typer.Option("--labels", help="The labels store.")] = Path(
        "labels.zarr"
    ),
    source: Annotated[
        str | None,
        typer.Option(
            "--source",
            help="The dataset, where it is not the one recorded in the labels.",
            show_default=False,
        ),
    ] = None,
    save: Annotated[
        Path | None,
        typer.Option(
            "--save",
            help="Write the recording to FILE.rrd and exit (no display needed).",
            metavar="FILE.rrd",
            show_default=False,
        ),
    ] = None,
    web: Annotated[
        bool, typer.Option("--web", help="Serve the web viewer on localhost until Ctrl-C.")
    ] = False,
    connect: Annotated[
        str | None,
        typer.Option(
            "--connect",
            help="Send to a running viewer: host:port, a port, or a rerun+http:// URL.",
            metavar="ADDR",
            show_default=False,
        ),
    ] = None,
    strict: Annotated[
        bool,
        typer.Option("--strict", help="Recompute the source's SHA-256; any mismatch is an error."),
    ] = False,
    overwrite: OverwriteOption = False,
) -> None:
    opts = Options(
        episodes=list(episodes or []),
        all=all_,
        labels=labels,
        source=source,
        save=save,
        web=web,
        connect=connect,
        strict=strict,
        overwrite=overwrite,
    )
    from skip_cli.exceptions import SkipError

    try:
        run_view(opts)
    except SkipError as e:
        fail(COMMAND, str(e))
    except OSError as e:
        fail(COMMAND, f"{e.filename or ''}: {e.strerror or e}".lstrip(": "))
    except ViewerError as e:
        fail(COMMAND, str(e), code=1)
    except KeyboardInterrupt:
        stopped(COMMAND)


class ViewerError(Exception):
    """Rerun could not start a viewer, a server or a connection (not an input error)."""


def warn(message: str) -> None:
    print(f"{COMMAND}: warning: {message}", file=sys.stderr)


def check_usage(opts: Options) -> None:
    """Usage errors, found before anything is read."""
    from skip_cli.exceptions import ParameterError
    from skip_cli.labels import check_output
    from skip_cli.view import has_display

    chosen = [
        flag
        for flag, on in (
            ("--save", opts.save is not None),
            ("--web", opts.web),
            ("--connect", opts.connect is not None),
        )
        if on
    ]
    if len(chosen) > 1:
        raise ParameterError(f"{' and '.join(chosen)} exclude each other: choose one")
    if opts.all and opts.episodes:
        raise ParameterError("name episodes or pass --all, not both")
    if not opts.all and not opts.episodes:
        raise ParameterError("name at least one episode (demo_12, episode_3, 3, 0:5) or pass --all")
    if opts.connect is not None:
        check_viewer_address(opts.connect)
    if opts.mode == "spawn" and not has_display():
        raise ParameterError(
            "no display to open the viewer on (DISPLAY is not set): pass --save FILE.rrd "
            "to write a recording, or --web to serve the web viewer"
        )
    if opts.save is not None:
        try:
            os.fspath(opts.save).encode("utf-8")
        except UnicodeEncodeError:  # Rerun takes str paths only: a traceback, at the end
            raise ParameterError(
                f"--save {os.fsdecode(opts.save)!r}: the file name is not valid UTF-8"
            ) from None
        inputs: list[str | os.PathLike[str]] = [opts.labels]
        if opts.source is not None:
            inputs.append(opts.source)
        # What --overwrite may replace is checked with every input known (run_view): a
        # source the labels record is said to be an input, not to be no recording.
        check_output(opts.save, overwrite=opts.overwrite, inputs=inputs)


VIEWER_SCHEMES = ("rerun", "rerun+http", "rerun+https")
"""The URL schemes Rerun connects to."""


def check_viewer_address(addr: str) -> None:
    """A ``--connect`` address that cannot name a viewer is a usage error, told before
    anything is read (a port past 65535 was one line, but with exit 1, after the reading)."""
    from urllib.parse import urlsplit

    from skip_cli.exceptions import ParameterError
    from skip_cli.view import grpc_url

    if not addr.strip():
        raise ParameterError("--connect needs an address: a port, host:port or a rerun+http:// URL")
    url = grpc_url(addr)
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError as e:
        raise ParameterError(f"--connect {addr}: not a viewer address ({e})") from None
    if parts.scheme not in VIEWER_SCHEMES:
        raise ParameterError(
            f"--connect {addr}: not a viewer address (a port, host:port, or a URL of "
            f"{', '.join(s + '://' for s in VIEWER_SCHEMES)})"
        )
    if not parts.hostname:
        raise ParameterError(f"--connect {addr}: not a viewer address (no host)")
    if parts.path.rstrip("/") != "/proxy" or parts.query or parts.fragment:
        raise ParameterError(
            f"--connect {addr}: not a viewer address (a Rerun URL names the path /proxy: "
            "rerun+http://host:port/proxy)"
        )
    if port == 0:
        raise ParameterError(f"--connect {addr}: not a viewer address (port 0)")


RRD_MAGIC = b"RRF"
"""The first bytes of a Rerun ``.rrd`` file (``RRF0``, ``RRF1``, ``RRF2``: its versions)."""


def is_recording(path: Path) -> bool:
    """True for a Rerun recording: what ``--save --overwrite`` may replace (any file was, a
    dataset included)."""
    try:
        with path.open("rb") as f:
            head = f.read(4)
    except OSError:
        return False
    return path.is_file() and len(head) == 4 and head.startswith(RRD_MAGIC)


def require_rerun() -> None:
    """One clear line where the ``view`` extra is not installed."""
    from skip_cli.exceptions import ParameterError, install_hint

    try:
        import rerun  # noqa: F401
    except ImportError:
        raise ParameterError(f"skip-view needs rerun-sdk 0.41: {install_hint('view')}") from None


def chosen_episodes(labels: Labels, opts: Options, source_names: Sequence[str]) -> list[int]:
    """Positions in the labels of the episodes named (in the order given, without repeats).

    Each argument is taken as ``--episodes`` takes it (SPEC section 5): an exact name wins,
    else ``N``, ``episode_N`` and ``A:B`` are positions in the source's order, which are the
    labels' own only where every episode was labeled (:meth:`Labels.select`)."""
    if opts.all:
        return list(range(len(labels)))
    out: list[int] = []
    for which in opts.episodes:
        for i in labels.select(which, source_names):
            if i not in out:
                out.append(i)
    return out


def run_view(opts: Options) -> None:
    """The whole command: check, read, then save, serve or send the recordings."""
    from skip_cli.labels import check_output
    from skip_cli.labels import open as open_labels
    from skip_cli.sources import as_source, open_source
    from skip_cli.view import (
        CameraFinder,
        blueprint_for,
        load_episode,
        selection_from_keys,
    )

    check_usage(opts)
    require_rerun()
    labels = open_labels(opts.labels)
    source_path = labels.source_path() if opts.source is None else as_source(opts.source)
    if opts.save is not None:
        check_output(
            opts.save,
            overwrite=opts.overwrite,
            inputs=(opts.labels, source_path),
            replaces=("a Rerun recording", is_recording),
        )
    for message in labels.check_source(source_path, strict=opts.strict):
        warn(message)
    selection = selection_from_keys(labels.keys)
    serve = False
    with (
        open_source(source_path, format=labels.source.get("format")) as src,
        CameraFinder(src) as cameras,
    ):
        positions = chosen_episodes(labels, opts, src.episodes())
        episodes = [
            load_episode(labels, i, src, selection=selection, cameras=cameras) for i in positions
        ]
        for ep in episodes:
            for note in ep.notes:
                warn(note)
        blueprint = blueprint_for(episodes)
        if opts.mode == "save":
            assert opts.save is not None
            save_rrd(
                episodes,
                blueprint,
                opts.save,
                overwrite=opts.overwrite,
                inputs=(opts.labels, source_path),
            )
            frames = sum(ep.frames for ep in episodes)
            count = f"{len(episodes)} episode{'s' if len(episodes) > 1 else ''}"
            print(f"{COMMAND}: wrote {opts.save} ({count}, {frames} frames)")
        else:
            serve = stream(episodes, blueprint, opts)
    if serve:
        wait_for_interrupt()


def save_rrd(
    episodes: list[EpisodeData],
    blueprint: rrb.Blueprint,
    out: Path,
    *,
    overwrite: bool,
    inputs: Sequence[str | os.PathLike[str]] = (),
) -> None:
    """Write one recording per episode into ``out`` (with the blueprint), by way of a
    temporary sibling renamed into place (SPEC section 6)."""
    import shutil
    import uuid

    from skip_cli.exceptions import DataError
    from skip_cli.labels import check_output

    tag = uuid.uuid4().hex[:8]
    partial = out.with_name(f".{out.name}.{tag}.partial")
    parts_dir = out.with_name(f".{out.name}.{tag}.parts")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        partial.touch()  # rerun's own error for an unwritable place comes with a log line
    except OSError as e:
        raise DataError(f"{out}: cannot write the recording ({e.strerror or e})") from None
    try:
        if len(episodes) == 1:
            _save_one(episodes[0], blueprint, partial)
        else:
            parts_dir.mkdir()
            parts = []
            for k, ep in enumerate(episodes):
                part = parts_dir / f"{k}.rrd"
                _save_one(ep, blueprint if k == 0 else None, part)
                parts.append(part)
            merge_rrd(parts, partial)
        check_output(
            out, overwrite=overwrite, inputs=inputs, replaces=("a Rerun recording", is_recording)
        )
        os.replace(partial, out)
    finally:
        if parts_dir.exists():
            shutil.rmtree(parts_dir)
        if partial.exists():
            partial.unlink()


def _save_one(ep: EpisodeData, blueprint: rrb.Blueprint | None, path: Path) -> None:
    from skip_cli.exceptions import DataError
    from skip_cli.view import log_episode, new_recording

    rec = new_recording()
    try:
        rec.save(path, default_blueprint=blueprint)
    except RuntimeError as e:  # rerun's own error for a file it cannot create
        raise DataError(f"{path.parent}: cannot write a recording there ({e})") from None
    log_episode(rec, ep)
    rec.flush()
    rec.disconnect()


def merge_rrd(parts: list[Path], out: Path) -> None:
    """Merge several ``.rrd`` files (one recording each) into one with Rerun's own
    ``rerun rrd merge``: the SDK writes one recording per file, and files with footers
    cannot simply be concatenated."""
    import subprocess

    cmd = [sys.executable, "-m", "rerun_cli", "rrd", "merge", *map(str, parts), "-o", str(out)]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0 or not out.exists():
        lines = [line for line in done.stderr.splitlines() if line.strip()]
        raise ViewerError(
            f"{out}: rerun rrd merge failed: {lines[-1] if lines else done.returncode}"
        )


def stream(episodes: list[EpisodeData], blueprint: rrb.Blueprint, opts: Options) -> bool:
    """Send the recordings to the native viewer, the web viewer or a running viewer.
    True when a server was started that must be kept alive (``--web``)."""
    import rerun as rr

    from skip_cli.view import grpc_url, has_display, log_episode, new_recording

    recs = [new_recording() for _ in episodes]
    if opts.mode == "web":
        check_ports_free((GRPC_PORT, "Rerun's gRPC server"), (WEB_PORT, "Rerun's web viewer"))
    try:
        if opts.mode == "web":
            # The server keeps the blueprint and the data for viewers that connect later.
            url = recs[0].serve_grpc(grpc_port=GRPC_PORT, default_blueprint=blueprint)
            for rec in recs[1:]:
                rec.connect_grpc(url)
            rr.serve_web_viewer(web_port=WEB_PORT, open_browser=has_display(), connect_to=url)
        else:
            if opts.mode == "connect":
                assert opts.connect is not None
                url = grpc_url(opts.connect)
            else:
                recs[0].spawn(port=GRPC_PORT, connect=False)
                url = f"rerun+http://127.0.0.1:{GRPC_PORT}/proxy"
            if opts.mode == "connect":
                check_reachable(url)
            else:
                try:
                    check_reachable(url, wait_s=15.0)
                except ViewerError as e:
                    raise ViewerError(f"the native Rerun viewer did not start: {e}") from None
            for rec in recs:
                rec.connect_grpc(url)
            # Active at once, even where the viewer kept another layout for skip-view.
            recs[0].send_blueprint(blueprint, make_active=True, make_default=True)
    except (RuntimeError, ValueError, OSError) as e:
        what = {"web": "web viewer", "connect": "connection", "spawn": "viewer"}[opts.mode]
        raise ViewerError(f"cannot start the Rerun {what}: {e}") from None
    for rec, ep in zip(recs, episodes, strict=True):
        log_episode(rec, ep)
    try:
        for rec in recs:
            # Bounded: a viewer that stops reading mid-stream would be waited on for ever.
            rec.flush(timeout_sec=FLUSH_S)
    except RuntimeError as e:
        raise ViewerError(f"cannot reach the Rerun viewer at {url}: {e}") from None
    if opts.mode == "web":
        from urllib.parse import quote

        print(
            f"{COMMAND}: serving {len(episodes)} episode(s) at "
            f"http://localhost:{WEB_PORT}/?url={quote(url, safe='')} (Ctrl-C stops)",
            file=sys.stderr,
            flush=True,
        )
        _keep.extend(recs)
        return True
    for rec in recs:
        rec.disconnect()
    return False


def check_reachable(url: str, *, wait_s: float = 0.0) -> None:
    """Fail in one line, before any data is sent, where nothing listens at ``url`` (Rerun
    itself would retry, then log several lines while dropping the data). ``wait_s`` gives
    a viewer that is starting up time to open its port."""
    import socket
    import time
    from urllib.parse import urlsplit

    parts = urlsplit(url.replace("rerun+", "", 1))
    host = parts.hostname or "127.0.0.1"
    deadline = time.monotonic() + wait_s
    while True:
        try:
            port = parts.port or (443 if parts.scheme in ("https", "rerun") else 80)
            with socket.create_connection((host, port), timeout=3) as conn:
                if parts.scheme == "http" and not speaks_http2(conn):
                    raise ViewerError(
                        f"something listens at {url}, but no Rerun viewer or server: it does "
                        "not answer gRPC (another service on that port?)"
                    )
                return
        except ValueError as e:
            raise ViewerError(f"{url}: not a viewer address ({e})") from None
        except OSError as e:
            if time.monotonic() >= deadline:
                raise ViewerError(f"no Rerun viewer or server answers at {url} ({e})") from None
            time.sleep(0.2)


def speaks_http2(conn: socket.socket, timeout: float = 3.0) -> bool:
    """Whether the server on ``conn`` answers HTTP/2's connection preface with its SETTINGS
    frame, as every gRPC server (a Rerun viewer's) does at once. Something else on the port
    (an HTTP/1 server, a service that says nothing) would take Rerun's data and never
    acknowledge it, and the flush wait for ever."""
    conn.settimeout(timeout)
    try:
        conn.sendall(HTTP2_PREFACE + b"\x00\x00\x00\x04\x00\x00\x00\x00\x00")  # empty SETTINGS
        head = b""
        while len(head) < 9:
            more = conn.recv(9 - len(head))
            if not more:
                return False
            head += more
    except OSError:  # a timeout included
        return False
    return head[3] == 0x04  # the frame type: SETTINGS


def check_ports_free(*ports: tuple[int, str]) -> None:
    """One line where a port ``--web`` serves on is taken (Rerun logs four lines, then fails
    with a message about the viewer it could not reach)."""
    import socket

    for port, what in ports:
        with socket.socket() as s:
            # As a server binds: a port left in TIME_WAIT by a viewer just closed is free.
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(("0.0.0.0", port))
            except OSError as e:
                raise ViewerError(
                    f"port {port}, which {what} serves on, is in use (another viewer or "
                    f"skip-view --web?): {e.strerror or e}"
                ) from None


_keep: list[rr.RecordingStream] = []
"""The served recordings: the gRPC server lives as long as its recording."""


def wait_for_interrupt() -> None:
    """Keep the web viewer's servers up until Ctrl-C (or SIGTERM)."""
    import signal
    import time

    def stop(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        print(f"{COMMAND}: stopped", file=sys.stderr)
    finally:
        _keep.clear()


def main() -> None:
    """The ``skip-view`` console script."""
    sigterm_as_sigint()
    app()


if __name__ == "__main__":
    main()
