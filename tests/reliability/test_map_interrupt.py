"""An interrupted ``irujax map`` / ``irujax simulate`` leaves nothing partial behind.

Each subprocess test starts ``python -m irujax ...`` and sends SIGINT or SIGTERM at a known
point, found by watching the process from outside (no test hook in irujax):

- ``networks``: the hidden ``.<out>.*.partial`` folder has appeared (the output directory is
  open; the process loads the networks and compiles);
- ``mapping``: the progress bar on stderr shows at least one of the 16 frames mapped and
  not all of them;
- ``writing``: ``map.geojson`` has appeared inside the ``.partial`` folder (exports, the
  evaluation and the pictures are being written).

Then: exit status 128 + signal (130 for SIGINT, 143 for SIGTERM), one line on stderr
(``irujax: interrupted``, no traceback), and the folder holding ``--out`` exactly as it was
before the run, byte for byte (SHA-256 of every file): no ``--out``, no ``.partial``,
``.old`` or ``.tmp`` sibling, no parent folder created for it; an existing ``--out``
replaced with ``--force`` is left as it was.

The in-process tests pin the signal handling of ``irujax.atomic`` at points a subprocess
cannot be made to hit: during the rename pair of the commit, during the clean-up, inside a
garbage-collector callback.
"""

import gc
import os
import re
import shutil
import signal
import sys
import threading
import time
from pathlib import Path

import pytest

from irujax import atomic
from tests.reliability.conftest import map_args, snapshot, start_cli

FRAMES = 16


class Watched:
    """A CLI subprocess whose stdout/stderr are collected by threads while it runs."""

    def __init__(self, args: list[str], cache: Path):
        self.proc = start_cli(args, cache)
        self.out_chunks: list[bytes] = []
        self.err_chunks: list[bytes] = []
        self._threads = [threading.Thread(target=self._pump, args=(s, b), daemon=True)
                         for s, b in ((self.proc.stdout, self.out_chunks),
                                      (self.proc.stderr, self.err_chunks))]
        for t in self._threads:
            t.start()

    @staticmethod
    def _pump(stream, chunks):
        for block in iter(lambda: stream.read1(4096), b""):
            chunks.append(block)

    @property
    def stderr(self) -> str:
        return b"".join(self.err_chunks).decode(errors="replace")

    @property
    def stdout(self) -> str:
        return b"".join(self.out_chunks).decode(errors="replace")

    def finish(self, timeout: float = 120) -> int:
        rc = self.proc.wait(timeout=timeout)
        for t in self._threads:
            t.join(timeout=10)
        return rc


def _partials(parent: Path, name: str) -> list[Path]:
    return sorted(parent.glob(f".{name}.*.partial")) if parent.is_dir() else []


def _frames_done(stderr: str) -> int:
    done = re.findall(rf"(\d+)/{FRAMES} ", stderr)
    return int(done[-1]) if done else 0


TRIGGERS = {
    "networks": lambda parent, name, w: bool(_partials(parent, name)),
    "mapping": lambda parent, name, w: 1 <= _frames_done(w.stderr) < FRAMES,
    "writing": lambda parent, name, w: any((p / "map.geojson").exists()
                                           for p in _partials(parent, name)),
}


def _interrupt(w: Watched, trigger, parent: Path, name: str, sig: int, limit: float = 240):
    """Polls every 2 ms until ``trigger`` holds, then sends ``sig``; returns the exit status
    and what the trigger saw at that moment."""
    t0 = time.monotonic()
    while not trigger(parent, name, w):
        assert w.proc.poll() is None, f"finished before the trigger: {w.stderr[-500:]}"
        assert time.monotonic() - t0 < limit, "trigger never fired"
        time.sleep(0.002)
    seen = {"frames": _frames_done(w.stderr)}
    w.proc.send_signal(sig)
    return w.finish(), seen


def _assert_clean_interrupt(rc: int, w: Watched, sig: int) -> None:
    assert rc == 128 + sig, (rc, w.stderr[-2000:])
    assert "Traceback" not in w.stderr and "Exception ignored" not in w.stderr, w.stderr
    lines = [ln for ln in re.split(r"[\r\n]", w.stderr) if ln.strip()]
    assert lines[-1] == "irujax: interrupted"
    assert all(ln == "irujax: interrupted" or "frame" in ln for ln in lines), lines
    assert "wrote" not in w.stdout


CASES = [
    # (phase, signal, an existing --out replaced with --force?)
    pytest.param("networks", signal.SIGTERM, False, id="networks-SIGTERM-new"),
    pytest.param("mapping", signal.SIGINT, True, id="mapping-SIGINT-force"),
    pytest.param("writing", signal.SIGTERM, True, id="writing-SIGTERM-force"),
    pytest.param("networks", signal.SIGINT, True, id="networks-SIGINT-force",
                 marks=pytest.mark.slow),
    pytest.param("mapping", signal.SIGTERM, False, id="mapping-SIGTERM-new",
                 marks=pytest.mark.slow),
    pytest.param("writing", signal.SIGINT, False, id="writing-SIGINT-new",
                 marks=pytest.mark.slow),
]


@pytest.mark.parametrize("phase,sig,existing", CASES)
def test_interrupted_map_leaves_no_trace(phase, sig, existing, long_dataset, tiny_checkpoints,
                                         reference_run, warm_cache, tmp_path):
    if existing:
        parent = tmp_path
        out = parent / "out"
        shutil.copytree(reference_run, out)  # a real earlier map, replaced only if complete
        args = map_args(long_dataset, out, tiny_checkpoints, "--force")
    else:
        parent = tmp_path / "new" / "deeper"  # folders irujax must create, and remove again
        out = parent / "out"
        args = map_args(long_dataset, out, tiny_checkpoints)
    before = snapshot(tmp_path)
    # one frame per chunk, so that the mapping phase lasts a while
    w = Watched([*args, "--set", "chunk_size=1"], warm_cache)
    rc, seen = _interrupt(w, TRIGGERS[phase], parent, out.name, sig)
    _assert_clean_interrupt(rc, w, sig)
    if phase == "mapping":
        assert 1 <= seen["frames"] < FRAMES
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("sig", [
    pytest.param(signal.SIGTERM, id="SIGTERM"),
    pytest.param(signal.SIGINT, id="SIGINT", marks=pytest.mark.slow),
])
def test_interrupted_simulate_while_building_the_scene(sig, warm_cache, tmp_path):
    out = tmp_path / "sim"
    with atomic.output_directory(out, marker=True) as tmp:  # an earlier irujax output
        (tmp / "mine.txt").write_text("an earlier dataset\n")
    before = snapshot(tmp_path)
    w = Watched(["simulate", "--out", str(out), "--seed", "5", "--frames", "40",
                 "--image-size", "480x270", "--force"], warm_cache)
    rc, _ = _interrupt(w, TRIGGERS["networks"], tmp_path, out.name, sig)
    _assert_clean_interrupt(rc, w, sig)
    assert snapshot(tmp_path) == before


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupted_simulate_while_writing_frames(sig, warm_cache, tmp_path):
    out = tmp_path / "sim"
    before = snapshot(tmp_path)
    w = Watched(["simulate", "--out", str(out), "--seed", "5", "--frames", "40",
                 "--image-size", "480x270"], warm_cache)

    def frames_written(parent, name, w):
        return any((p / "infrastructure-side" / "velodyne" / "000003.pcd").exists()
                   for p in _partials(parent, name))

    rc, _ = _interrupt(w, frames_written, tmp_path, out.name, sig)
    _assert_clean_interrupt(rc, w, sig)
    assert snapshot(tmp_path) == before


# -- irujax.atomic in process: points a subprocess cannot be aimed at ------------------------


def _send_to_self(sig: int) -> None:
    os.kill(os.getpid(), sig)


@pytest.fixture(autouse=True)
def _sigint_not_ignored():
    """A shell starts background jobs with SIGINT ignored (``cmd &`` without job control), and
    irujax rightly leaves an ignored signal ignored; the in-process tests below need it
    handled, as in a terminal."""
    old = signal.getsignal(signal.SIGINT)
    if old is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def test_an_ignored_signal_stays_ignored(tmp_path):
    """``nohup``-style: with SIGTERM ignored on entry, a SIGTERM neither interrupts nor discards."""
    old = signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        with atomic.output_directory(tmp_path / "out") as tmp:
            _send_to_self(signal.SIGTERM)
            (tmp / "x").write_text("x")
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGTERM, old)
    assert (tmp_path / "out" / "x").read_text() == "x"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_between_the_two_renames_of_a_commit(sig, tmp_path, monkeypatch):
    """The commit of a --force replacement is two renames (old aside, new in): a signal in
    between used to leave no output at all (and the old one in a hidden ``.old``)."""
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    real_replace = os.replace
    calls = []

    def replace(a, b):
        calls.append((a, b))
        if len(calls) == 1:
            _send_to_self(sig)  # arrives after the old output was moved aside
        real_replace(a, b)

    monkeypatch.setattr(atomic.os, "replace", replace)
    with pytest.raises(atomic.Interrupted) as e:
        with atomic.output_directory(out, force=True) as tmp:
            (tmp / "new.txt").write_text("new")
    assert e.value.signum == sig and len(calls) == 2
    # the commit completed, then the signal was acted on: the new output, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert [p.name for p in out.iterdir()] == ["new.txt"]


def test_second_signal_during_clean_up_still_cleans_up(tmp_path, monkeypatch):
    out = tmp_path / "a" / "b" / "out"
    real_rmtree = shutil.rmtree

    def rmtree(p, *a, **k):
        _send_to_self(signal.SIGINT)  # the impatient second Ctrl-C
        real_rmtree(p, *a, **k)

    monkeypatch.setattr(atomic.shutil, "rmtree", rmtree)
    with pytest.raises(KeyboardInterrupt):
        with atomic.output_directory(out) as tmp:
            for i in range(50):
                (tmp / f"{i}.bin").write_bytes(b"x" * 1000)
            _send_to_self(signal.SIGTERM)
    assert list(tmp_path.iterdir()) == []  # no .partial, and a/ b/ were removed again


def test_signal_inside_a_gc_callback_is_not_lost(tmp_path):
    """CPython drops (prints as "ignored") an exception raised in a gc callback, where JAX's
    callback spends enough time for a Ctrl-C to land there: the interrupt used to vanish and
    the run to complete with exit status 0."""
    unraisable = []
    fired = []

    def callback(phase, info):
        if phase == "start" and not fired:
            fired.append(True)
            _send_to_self(signal.SIGINT)
            for _ in range(1000):  # bytecodes: the handler runs here, inside the callback
                pass

    old_hook = sys.unraisablehook
    sys.unraisablehook = unraisable.append
    gc.callbacks.append(callback)
    try:
        with pytest.raises(atomic.Interrupted) as e:
            with atomic.output_directory(tmp_path / "out") as tmp:
                (tmp / "x").write_text("x")
                gc.collect()
                assert fired and atomic.interrupted() == signal.SIGINT
                (tmp / "y").write_text("y")  # not interrupted yet: it was a gc callback
    finally:
        gc.callbacks.remove(callback)
        sys.unraisablehook = old_hook
    assert e.value.signum == signal.SIGINT
    assert unraisable == []  # nothing printed as "Exception ignored"
    assert list(tmp_path.iterdir()) == []  # and the output was not committed


def test_ignored_sigint_stays_ignored():
    """``nohup irujax map ... &``: SIGINT ignored by the caller stays ignored."""
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with atomic.interrupt_guard():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, old)


def test_cli_exit_status_names_the_signal(tmp_path, monkeypatch):
    """In process: the command's run() interrupted by each signal -> 128 + signum, one line."""
    from irujax import cli
    from irujax.commands import map as map_command

    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    for sig in (signal.SIGINT, signal.SIGTERM):
        monkeypatch.setattr(map_command, "run", lambda args, sig=sig: _send_to_self(sig) or 0)
        assert cli.main(["map", str(tmp_path), "--out", str(tmp_path / "o"), "-q"]) == 128 + sig
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


# -- the first second: before the command starts (issue 20) ----------------------------------


def test_import_irujax_does_not_import_jax():
    """``import irujax`` imported JAX (through ``irujax.types``), so JAX's gc callback existed
    before ``irujax.cli.main`` installed its signal handling: a Ctrl-C in the first 1-2 s
    could land there, be printed as "Exception ignored in _xla_gc_callback" and be dropped,
    and the run went on and wrote its output."""
    import subprocess

    code = ("import sys, irujax, irujax.cli, irujax.atomic, irujax.errors; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & "
            "{'jax', 'jaxlib', 'numpy', 'warp', 'flax'}))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"
    from irujax import MapClass  # the lazy re-export still works

    assert MapClass.LANE_DIVIDER.name == "LANE_DIVIDER"


def test_main_handles_signals_before_anything_else(monkeypatch):
    """``main`` installed its handlers only after building the parser and configuring
    logging (and ``python -m irujax`` had imported JAX before that)."""
    from irujax import cli

    seen = []
    real = cli.build_parser

    def spy():
        seen.append((signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)))
        return real()

    monkeypatch.setattr(cli, "build_parser", spy)
    assert cli.main(["--quiet"]) == 2  # no command: the help, exit 2
    assert seen == [(atomic._handler, atomic._handler)]


def _handles_sigterm(pid: int) -> bool:
    """Whether the process has a handler for SIGTERM (``SigCgt`` in /proc): Python installs
    none by itself, so this says irujax's handling is in place."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("SigCgt:"):
                    return bool(int(line.split()[1], 16) & (1 << (signal.SIGTERM - 1)))
    except OSError:
        pass
    return False


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc")
def test_interrupt_as_soon_as_handled_stops_the_run(long_dataset, tiny_checkpoints, warm_cache,
                                                    tmp_path):
    """SIGINT the moment irujax handles signals (about 0.1 s in, while the command imports
    JAX): exit 130, one line, nothing written."""
    out = tmp_path / "new" / "out"
    before = snapshot(tmp_path)
    w = Watched(map_args(long_dataset, out, tiny_checkpoints), warm_cache)
    t0 = time.monotonic()
    while not _handles_sigterm(w.proc.pid):
        assert w.proc.poll() is None, w.stderr[-500:]
        assert time.monotonic() - t0 < 60
        time.sleep(0.001)
    w.proc.send_signal(signal.SIGINT)
    rc = w.finish()
    _assert_clean_interrupt(rc, w, signal.SIGINT)
    assert snapshot(tmp_path) == before
