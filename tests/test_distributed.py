"""Several processes (jax.distributed, gloo on the CPU): the same image, faults, bad flags.

The workers are ``jaxrt render`` processes started here on loopback, each
with one CPU device, a free port each test, the same jaxrt as this test
(PYTHONPATH passed through) and the suite's compilation cache. Timeouts are
generous (the CI machine may be loaded) and bound a hang; no assertion is
about time.
"""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import jaxrt
from jaxrt import cli
from jaxrt.cli import main

# Its tests share module-scoped fixtures: pytest-xdist (--dist loadgroup) keeps them on one worker.
pytestmark = pytest.mark.xdist_group("distributed")

ROOT = Path(__file__).resolve().parent.parent
SIZE = 32
#: fig14 (direct light) with edge anti-aliasing: both gathers (tiles, then edge pixels) run.
ARGS = ["--scene", "fig14", "--width", str(SIZE), "--height", str(SIZE), "--aa", "jittered:4", "--tile-size", "128"]
#: Seconds a whole multi-process run may take before the test calls it a hang.
HANG = 300


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def worker_env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=1"  # one device a process
    env["JAX_PLATFORMS"] = "cpu"
    env["JAXRT_CACHE_DIR"] = os.environ.get("JAXRT_TEST_CACHE", str(ROOT / ".jax_cache"))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def start(n, out, tmp_path, extra=(), per_process=None, port=None):
    """``n`` workers rendering to ``out``; stderr of process ``i`` in ``tmp_path / f"err{i}"``."""
    port = port or free_port()
    procs = []
    for i in range(n):
        args = [sys.executable, "-m", "jaxrt.cli", "render", *ARGS, "-o", str(out),
                "--coordinator", f"127.0.0.1:{port}", "--num-processes", str(n), "--process-id", str(i), *extra,
                *(per_process(i) if per_process else ())]
        err = open(tmp_path / f"err{i}", "w")
        procs.append(subprocess.Popen(args, env=worker_env(), stdout=subprocess.DEVNULL,
                                      stderr=err, cwd=tmp_path))
        err.close()
    return procs


def finish(procs, tmp_path):
    """Exit codes and stderr texts; kills everything still running after :data:`HANG` seconds."""
    deadline = time.monotonic() + HANG
    codes = []
    for p in procs:
        try:
            codes.append(p.wait(timeout=max(1.0, deadline - time.monotonic())))
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            pytest.fail(f"workers still running after {HANG} s (a hang): " + "\n".join(errors(tmp_path, len(procs))))
    return codes, errors(tmp_path, len(procs))


def errors(tmp_path, n):
    return [(tmp_path / f"err{i}").read_text() for i in range(n)]


@pytest.fixture(scope="module")
def reference():
    """The single-process frame, as ``jaxrt render`` without the distributed flags computes it."""
    p = jaxrt.get_preset("fig14", SIZE, SIZE)
    s = p.settings.replace(aa="jittered:4")
    return np.asarray(jaxrt.render_tiles(p.scene, p.camera, s, tile_size=128, progress=False, seed=0))


@pytest.mark.parametrize("n", [2, 3])
def test_every_process_count_gives_the_single_process_image_bit_for_bit(tmp_path, reference, n):
    out = tmp_path / "frame.npy"
    codes, errs = finish(start(n, out, tmp_path), tmp_path)
    assert codes == [0] * n, errs
    np.testing.assert_array_equal(np.load(out), reference)  # exact: the same executable for every tile
    assert f"over {n} processes" in errs[0]  # process 0 wrote the file and says so
    for i in range(1, n):  # every other process logs its own share and that process 0 writes
        assert f"jaxrt [{i}/{n}]: render:" in errs[i] and "process 0 writes" in errs[i], errs[i]
    assert sorted(f.name for f in tmp_path.iterdir() if not f.name.startswith("err")) == ["frame.npy"]


def test_frames_are_dealt_over_processes_and_match_one_process(tmp_path):
    out = tmp_path / "fly.npy"
    # fig02 without anti-aliasing: the vmapped frame program is this file's costliest compile,
    # and fig02's (flat colours) about half of fig14's (benchmarks/results/compile_times_*).
    codes, errs = finish(start(2, out, tmp_path, extra=["--frames", "3", "--scene", "fig02", "--aa", "none"]), tmp_path)
    assert codes == [0, 0], errs
    assert "3 frames of 32x32 over 2 processes" in errs[0], errs[0]
    p = jaxrt.get_preset("fig02", SIZE, SIZE)
    cams = cli.fly_through(p.camera, 3)
    # What `jaxrt render --frames 3` computes in one process: one vmapped batch of the 3 frames.
    one = np.asarray(jaxrt.parallel.render_batch(p.scene, jaxrt.parallel.stack_cameras(cams), p.settings, 0))
    paths = jaxrt.io.frame_paths(out, 3)
    for k, path in enumerate(paths):  # frames 0 and 2 from process 0, frame 1 from process 1
        np.testing.assert_array_equal(np.load(path), one[k])


@pytest.mark.parametrize("n, killed", [(3, 1), (2, 0)])
def test_a_killed_process_stops_the_others_with_a_clear_error_and_no_file(tmp_path, n, killed):
    out = tmp_path / "frame.png"
    procs = start(n, out, tmp_path, extra=["--peer-timeout", "10", "--width", "96", "--height", "96"])
    deadline = time.monotonic() + HANG
    while "settings agree" not in (tmp_path / f"err{killed}").read_text():  # it has joined; then kill it
        if time.monotonic() > deadline or procs[killed].poll() is not None:
            for p in procs:
                p.kill()
            pytest.fail("the worker never joined: " + "\n".join(errors(tmp_path, n)))
        time.sleep(0.05)
    procs[killed].send_signal(signal.SIGKILL)
    codes, errs = finish(procs, tmp_path)
    for i in range(n):
        if i == killed:
            assert codes[i] == -signal.SIGKILL
            continue
        ours = [l for l in errs[i].splitlines() if l.startswith("jaxrt: error:")]  # on a line of its own
        if killed == 0 and not ours:
            # The coordinator's death can reach JAX's own error poll before jaxrt's watchdog:
            # JAX then ends the process itself (SIGABRT) with this line. Either way: stopped, named.
            assert codes[i] == -signal.SIGABRT, errs[i]
            assert "Terminating process because the JAX distributed service detected fatal errors" in errs[i]
            continue
        assert codes[i] == 1 and ours, errs[i]
        assert ours[0].endswith("stopping, no image written"), ours[0]
        # Named: the quiet process (a watchdog), the lost coordinator, or the gather gloo saw fail.
        assert (f"process {killed} of {n} has given no sign of life" in ours[0]
                or "lost the coordinator" in ours[0] or "gather failed" in ours[0]), ours[0]
    # Nothing written: no image, no partial frame, no temporary file.
    assert sorted(f.name for f in tmp_path.iterdir() if not f.name.startswith("err")) == []


def test_mismatched_settings_are_refused_by_every_process_at_start(tmp_path):
    out = tmp_path / "frame.npy"
    codes, errs = finish(start(2, out, tmp_path, per_process=lambda i: ["--seed", str(i)]), tmp_path)
    assert codes == [2, 2], errs
    for err in errs:
        assert ("jaxrt: error: process 1 of 2 was started with other settings than process 0: --seed 1 against 0; "
                "start every process with the same command line") in err, err
    assert not out.exists()


def test_coordinator_port_in_use_is_a_clear_error(tmp_path, capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        code = main(["render", *ARGS, "-o", str(tmp_path / "x.npy"), "--coordinator", f"127.0.0.1:{port}",
                     "--num-processes", "2", "--process-id", "0"])
    err = capsys.readouterr().err
    assert code == 2
    assert f"jaxrt: error: --coordinator: port {port} is already in use on this host" in err
    assert "choose another port" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "args, message",
    [
        (["--num-processes", "2"], "--num-processes: needs --coordinator HOST:PORT"),
        (["--process-id", "1"], "--process-id: needs --coordinator HOST:PORT"),
        (["--coordinator", "127.0.0.1:1234", "--num-processes", "2"], "--coordinator: give --process-id too"),
        (["--coordinator", "127.0.0.1:1234", "--process-id", "0"], "--coordinator: give --num-processes too"),
        (["--coordinator", "127.0.0.1:1234", "--num-processes", "3", "--process-id", "3"],
         "--process-id: 3 is out of range for --num-processes 3; give 0 to 2"),
        (["--coordinator", "localhost", "--num-processes", "2", "--process-id", "0"],
         "--coordinator: 'localhost' is not HOST:PORT"),
        (["--coordinator", "h:70000", "--num-processes", "2", "--process-id", "0"], "--coordinator: 'h:70000' is not"),
        (["--num-processes", "0"], "--num-processes must be at least 1"),
        (["--process-id", "-1"], "--process-id must be 0 or more"),
        (["--peer-timeout", "0"], "--peer-timeout must be between 1 and 86400 seconds"),
        (["--distributed", "--coordinator", "h:1", "--num-processes", "2", "--process-id", "0"],
         "--distributed: detects the cluster itself"),
    ],
)
def test_bad_distributed_flags_give_one_line_before_any_work(tmp_path, capsys, args, message):
    code = main(["render", *ARGS, "-o", str(tmp_path / "x.npy"), *args])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "x.npy").exists()


def test_distributed_without_a_cluster_says_how_to_start_one(tmp_path):
    env = {k: v for k, v in worker_env().items() if not k.startswith(("SLURM_", "OMPI_", "PMI"))}
    r = subprocess.run([sys.executable, "-m", "jaxrt.cli", "render", *ARGS, "-o", str(tmp_path / "x.npy"),
                        "--distributed"], env=env, capture_output=True, text=True, timeout=HANG)
    assert r.returncode == 2, r.stderr
    line = [l for l in r.stderr.splitlines() if l.startswith("jaxrt: error:")]
    assert line and line[0].startswith("jaxrt: error: --distributed: no cluster found"), r.stderr
    assert "--coordinator HOST:PORT --num-processes N --process-id I" in line[0]
