"""Beyond one machine: a frame, or a batch of frames, over several processes with ``jax.distributed``.

``jaxrt render --coordinator HOST:PORT --num-processes N --process-id I``
(or ``--distributed`` on SLURM / Open MPI, which JAX detects) starts one
JAX process per task; they meet at process 0's coordinator, which also
serves a small key-value store, and exchange arrays through CPU collectives
(gloo). docs/distributed.md is the how-to.

How the work is split, on top of :mod:`jaxrt.parallel`:

* **One frame**: the frame's tiles are planned exactly as
  :func:`jaxrt.render_tiles` plans them (:func:`jaxrt.parallel.tile_plan`,
  with the cluster's device count), then dealt to processes like cards
  (tile ``k`` to process ``k mod N``). A tile already holds every ``T``-th
  pixel, so every process gets its share of the costly mirrors and glass
  and a static deal balances well; inside a process the tiles go through
  the report's work queue (``parallel.work_queue``) over its local devices.
  One ``process_allgather`` brings every tile to every process (the
  anti-aliasing pass needs the whole frame to find its edges); the edge
  pixels are then dealt the same way and gathered once more. Process 0
  writes the file.
* **A batch of frames** (``--frames``): frame ``f`` goes to process
  ``f mod N``, rendered in vmapped batches; one gather at the end.

Every tile runs the same executable and a pixel's random numbers key on
(seed, pixel, sample), so the image is **bit-identical** to the
single-process render for any number of processes and devices.

Faults: each process beats a counter in the key-value store every
:data:`BEAT` seconds and watches everyone else's; a process whose counter
stops for ``peer_timeout`` seconds, or a coordinator that stops answering,
makes every other process print one line naming it and exit (status 1)
without writing anything. A peer that dies during a gather is seen at once
(gloo reports the closed connection). Settings are compared at start
(:func:`check_same`): every process publishes what determines the image and
all of them refuse to start on any difference.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import math
import os
import socket
import sys
import threading
import time

import numpy as np

#: Seconds between two beats of a process's liveness counter.
BEAT = 1.0
#: Default seconds without a beat before a peer is declared gone (``--peer-timeout``).
PEER_TIMEOUT = 30.0
#: Default seconds for every process to join (``jax.distributed.initialize``'s timeout).
JOIN_TIMEOUT = 300
#: Seconds a non-main process waits between two progress lines.
LOG_EVERY = 5.0
#: Exit status when a peer fails (the others stop with it).
PEER_FAILED = 1


class DistributedError(RuntimeError):
    """A multi-process render that cannot start or go on; the message is one line and says what to do."""


@dataclasses.dataclass
class Cluster:
    """This process's place in a multi-process render."""

    process_id: int
    num_processes: int
    client: object  # jax's coordination client: key-value store and barriers
    coordinator: str
    peer_timeout: float = PEER_TIMEOUT
    #: Per gather: ``(phase, bytes received by this process, seconds waiting for the slowest process,
    #: seconds moving the data)``; per phase, seconds rendering this process's share.
    gathers: list = dataclasses.field(default_factory=list)
    render_seconds: dict = dataclasses.field(default_factory=dict)
    watchdog: "Watchdog | None" = None
    n_gathers: int = 0

    @property
    def is_main(self) -> bool:
        """Whether this is process 0, the one that gathers and writes."""
        return self.process_id == 0

    @property
    def name(self) -> str:
        """``"process I of N"``, for messages."""
        return f"process {self.process_id} of {self.num_processes}"

    def log(self, message: str) -> None:
        """Print ``message`` to stderr prefixed with this process's place in the cluster."""
        print(f"jaxrt [{self.process_id}/{self.num_processes}]: {message}", file=sys.stderr, flush=True)

    def timeout_ms(self) -> int:
        """``peer_timeout`` in milliseconds (what JAX's distributed client takes)."""
        return int(max(self.peer_timeout, 1.0) * 1000)


# --------------------------------------------------------------------------- start


def parse_address(text: str, flag: str = "--coordinator") -> tuple[str, int]:
    """``HOST:PORT`` -> ``(host, port)``; a one-line error naming ``flag`` otherwise."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise DistributedError(
            f"{flag}: {text!r} is not HOST:PORT; give e.g. {flag} 10.0.0.1:8476 (process 0's address "
            "and a free port from 1 to 65535)"
        )
    return host.strip("[]"), int(port)


def check_port_free(address: str) -> None:
    """Process 0 binds the coordinator on every interface at ``address``'s port; refuse a port in use.

    JAX's gRPC server only logs a failed bind and the process then dies
    without a Python error, so the port is tried here first.
    """
    _, port = parse_address(address)
    for family, host in ((socket.AF_INET, "0.0.0.0"), (socket.AF_INET6, "::")):
        try:
            s = socket.socket(family, socket.SOCK_STREAM)
        except OSError:  # no IPv6 on this host
            continue
        try:
            s.bind((host, port))
        except OSError as e:
            if e.errno in (errno.EADDRINUSE, errno.EACCES):
                why = "already in use" if e.errno == errno.EADDRINUSE else "not allowed for this user"
                raise DistributedError(
                    f"--coordinator: port {port} is {why} on this host (process 0 serves the coordinator "
                    f"there); choose another port, e.g. --coordinator {address.rpartition(':')[0]}:{free_port()}, "
                    "and give every process the same one"
                ) from None
            if e.errno != errno.EADDRNOTAVAIL:
                raise
        finally:
            s.close()


def free_port() -> int:
    """A TCP port free on this host right now (for loopback runs and the suggestion above)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def initialize(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    *,
    join_timeout: int = JOIN_TIMEOUT,
    peer_timeout: float = PEER_TIMEOUT,
) -> Cluster:
    """Join the cluster: explicit ``coordinator``/``num_processes``/``process_id``, or all ``None``
    for JAX's detection (SLURM, Open MPI, ...). Must run before JAX starts its backend."""
    import jax
    from jax._src import distributed as jax_distributed

    jax.config.update("jax_cpu_collectives_implementation", "gloo")  # CPU arrays between processes
    if coordinator is not None and process_id == 0:
        check_port_free(coordinator)
    try:
        jax.distributed.initialize(
            coordinator, num_processes, process_id,
            initialization_timeout=int(join_timeout),
            # JAX's own heartbeat stops a process with a fatal log; ours (Watchdog) speaks first.
            heartbeat_timeout_seconds=int(peer_timeout + 30),
            shutdown_timeout_seconds=int(peer_timeout + 30),
        )
    except (ValueError, RuntimeError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        if coordinator is None:
            raise DistributedError(
                f"--distributed: no cluster found ({first}); under SLURM run it with srun, under Open MPI "
                "with mpirun, otherwise give --coordinator HOST:PORT --num-processes N --process-id I"
            ) from None
        raise DistributedError(
            f"--coordinator: could not join {coordinator} as process {process_id} of {num_processes} within "
            f"{join_timeout} s ({first}); start every process with the same --coordinator and "
            "--num-processes, process 0 first reachable from the others"
        ) from None
    state = jax_distributed.global_state
    cluster = Cluster(jax.process_index(), jax.process_count(), state.client,
                      state.coordinator_address or coordinator or "?", float(peer_timeout))
    return cluster


# --------------------------------------------------------------------------- settings check


def fingerprint(*trees) -> str:
    """sha256 of the arrays of pytrees (scene, camera): the same on every process for the same input."""
    import hashlib

    import jax

    h = hashlib.sha256()
    for tree in trees:
        for leaf in jax.tree.leaves(tree):
            a = np.asarray(leaf)
            h.update(f"{a.dtype}{a.shape}".encode())
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]


def check_same(cluster: Cluster, config: dict, problem: str | None = None) -> None:
    """Every process publishes ``config`` (flag -> value, what decides the image); all refuse to go
    on if any differs from process 0's. ``problem`` (process 0 only: e.g. ``-o`` not writable) is
    raised on every process, so none is left waiting for the others."""
    client, me = cluster.client, cluster.process_id
    mine = dict(config, **({"__problem__": problem} if problem else {}))
    client.key_value_set(f"jaxrt/config/{me}", json.dumps(mine, sort_keys=True, default=str))
    wait = max(cluster.timeout_ms(), 60_000)
    try:
        configs = [json.loads(client.blocking_key_value_get(f"jaxrt/config/{q}", wait))
                   for q in range(cluster.num_processes)]
        client.wait_at_barrier("jaxrt/config-read", wait)  # nobody exits while another still reads
    except Exception as e:  # noqa: BLE001  (the coordination client raises its own runtime error)
        raise DistributedError(
            f"the processes did not all publish their settings within {wait // 1000} s "
            f"({str(e).strip().splitlines()[0]}); one of them failed at start, see its log"
        ) from None
    main = configs[0]
    if main.get("__problem__"):
        raise DistributedError(main["__problem__"] + (" (reported by process 0)" if me else ""))
    for q, other in enumerate(configs[1:], start=1):
        differ = [k for k in sorted(set(main) | set(other)) if main.get(k) != other.get(k) and k != "__problem__"]
        if differ:
            shown = "; ".join(f"{k} {_show(other.get(k))} against {_show(main.get(k))}" for k in differ[:3])
            raise DistributedError(
                f"process {q} of {cluster.num_processes} was started with other settings than process 0: "
                f"{shown}; start every process with the same command line (only --process-id differs)"
            )


def _show(value) -> str:
    return "(not set)" if value is None else str(value)


# --------------------------------------------------------------------------- liveness and progress


class Watchdog:
    """Beats this process's counter and watches the others'; stops the process when one goes quiet.

    Also refreshes process 0's progress bar from the cluster-wide counters
    (see :class:`ClusterProgress`), so its total moves as other processes
    finish work.
    """

    def __init__(self, cluster: Cluster):
        self.cluster, self.stop_event = cluster, threading.Event()
        self.bars: list = []
        self.thread = threading.Thread(target=self._run, daemon=True, name="jaxrt-watchdog")

    def start(self) -> "Watchdog":
        """Start the heartbeat thread; returns ``self``."""
        self.cluster.watchdog = self
        self.thread.start()
        return self

    def stop(self) -> None:
        """Stop the heartbeat thread (at a normal end of the render)."""
        self.stop_event.set()
        if self.thread.is_alive():
            self.thread.join()
        self.cluster.watchdog = None

    def _run(self) -> None:
        c = self.cluster
        others = [q for q in range(c.num_processes) if q != c.process_id]
        seen = {q: (None, time.monotonic()) for q in others}
        while not self.stop_event.is_set():
            now = time.monotonic()
            try:
                c.client.key_value_increment(f"jaxrt/alive/{c.process_id}", 1)
                reason = _try_get(c.client, ABORT_KEY)
                if reason is not None and not self.stop_event.is_set():
                    fail(c, reason, tell_others=False)
                for q in others:
                    value = _try_get(c.client, f"jaxrt/alive/{q}")
                    if value != seen[q][0]:
                        seen[q] = (value, now)
                for bar in list(self.bars):
                    bar.refresh_total()
            except Exception as e:  # noqa: BLE001  (the coordinator went away)
                if self.stop_event.is_set():
                    return
                fail(c, f"lost the coordinator at {c.coordinator} ({str(e).strip().splitlines()[0][:160]}); "
                        "process 0 was probably killed or crashed")
            for q, (_, last) in seen.items():
                if now - last > c.peer_timeout:
                    fail(c, f"process {q} of {c.num_processes} has given no sign of life for "
                            f"{c.peer_timeout:.0f} s (killed, crashed or stopped?)")
            self.stop_event.wait(BEAT)


def _try_get(client, key):
    try:
        return client.key_value_try_get(key)
    except Exception as e:  # noqa: BLE001
        if "NOT_FOUND" in str(e) or "not found" in str(e).lower():
            return None
        raise


def fail(cluster: Cluster, message: str, tell_others: bool = True) -> None:
    """Stop this process at once: one line, no file written, status :data:`PEER_FAILED`.

    The reason goes into the key-value store first (``jaxrt/abort``), where
    every other watchdog finds it at its next beat and stops with the same
    reason; process 0, which serves the store, waits a few beats for them
    before it exits. ``os._exit``, because JAX's shutdown would wait at its
    barrier for the process that failed.
    """
    if tell_others:
        try:
            cluster.client.key_value_set(ABORT_KEY, f"{cluster.name} saw: {message}")
        except Exception:  # noqa: BLE001  (the coordinator is gone, or another process told first)
            pass
    start = "\n" if cluster.is_main else ""  # off process 0's progress bar line
    print(f"{start}jaxrt: error: {cluster.name}: {message}; stopping, no image written", file=sys.stderr, flush=True)
    if cluster.is_main and cluster.num_processes > 1:
        time.sleep(3 * BEAT)  # the others read the reason before the store goes away
    os._exit(PEER_FAILED)


#: Where the first process to see a fault leaves its reason for the others.
ABORT_KEY = "jaxrt/abort"


class ClusterProgress:
    """The ``bar`` ``work_queue`` updates: counts go into one cluster-wide counter per phase.

    Process 0 shows a tqdm bar of the cluster's total; the others log a
    line at most every :data:`LOG_EVERY` seconds and when their share is done.
    """

    def __init__(self, cluster: Cluster, phase: str, total: int, mine: int, unit: str, show: bool):
        self.cluster, self.phase, self.total, self.mine, self.unit = cluster, phase, total, mine, unit
        self.key = f"jaxrt/progress/{phase}"
        self.done, self.last_log, self.show = 0, -math.inf, show  # the first piece is logged at once
        self.bar = None
        if cluster.is_main:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, unit=unit, unit_scale=True, disable=not show,
                            desc=f"{phase} ({cluster.num_processes} processes)")

    def __enter__(self):
        if self.cluster.watchdog is not None:
            self.cluster.watchdog.bars.append(self)
        return self

    def __exit__(self, *exc):
        if self.cluster.watchdog is not None and self in self.cluster.watchdog.bars:
            self.cluster.watchdog.bars.remove(self)
        if self.bar is not None:
            self.bar.close()
        return False

    def update(self, k: int) -> None:
        """Count ``k`` more finished pixels of this process (the work queue's progress callback)."""
        self.done += k
        total = self.cluster.client.key_value_increment(self.key, int(k))
        if self.bar is not None:
            self.bar.n = min(int(total), self.total)
            self.bar.refresh()
        elif self.show and (self.done >= self.mine or time.monotonic() - self.last_log >= LOG_EVERY):
            self.last_log = time.monotonic()
            self.cluster.log(f"{self.phase}: {self.done} of {self.mine} {self.unit} (this process's share)")

    def refresh_total(self) -> None:
        """Redraw process 0's bar with the cluster-wide total."""
        if self.bar is not None and not self.bar.disable:
            value = _try_get(self.cluster.client, self.key)
            if value is not None:
                self.bar.n = min(int(value), self.total)
                self.bar.refresh()


# --------------------------------------------------------------------------- gathering


def gather(cluster: Cluster, phase: str, block: np.ndarray) -> np.ndarray:
    """Every process's ``block`` (one shape everywhere), stacked ``(N, ...)`` on every process.

    Through ``process_allgather`` (gloo on the CPU). A peer that died makes
    gloo fail at once; that is reported as a clear error and stops this
    process (:func:`fail`).
    """
    from jax.experimental import multihost_utils

    start = time.perf_counter()
    cluster.n_gathers += 1
    try:  # first wait for the slowest process, so the gather's own time is the transfer
        cluster.client.wait_at_barrier(f"jaxrt/gather/{cluster.n_gathers}", 24 * 3600 * 1000)
    except Exception as e:  # noqa: BLE001
        fail(cluster, f"the {phase} gather's barrier failed ({str(e).strip().splitlines()[0][:200]}); "
                      "another process probably died")
    ready = time.perf_counter()
    try:
        out = np.asarray(multihost_utils.process_allgather(np.ascontiguousarray(block)))
    except Exception as e:  # noqa: BLE001  (gloo's error arrives as a ValueError or a JaxRuntimeError)
        fail(cluster, f"the {phase} gather failed ({str(e).strip().splitlines()[0][:200]}); "
                      "another process probably died")
    cluster.gathers.append((phase, block.nbytes * (cluster.num_processes - 1), ready - start,
                            time.perf_counter() - ready))
    return out


# --------------------------------------------------------------------------- rendering


def render_frame(scene, camera, settings, cluster: Cluster, *, tile_size: int = 1 << 18,
                 progress: bool = True, seed: int = 0, devices=None) -> np.ndarray:
    """One frame over every process's devices: the same ``(H, W, 3)`` array on every process,
    bit-identical to :func:`jaxrt.render_tiles`' frame."""
    import jax

    from .antialias import AntiAliasing
    from .parallel import RenderInterrupted
    from .render import dense_aa
    from .sampling import seed_word

    seed = seed_word(seed)
    if settings.aa.enabled and not dense_aa(settings.aa):
        frame = render_frame(scene, camera, settings.replace(aa=AntiAliasing()), cluster,
                             tile_size=tile_size, progress=progress, seed=seed, devices=devices)
        return _antialias(scene, camera, settings, frame, cluster, seed, devices, progress)
    from .parallel import render_tile, work_queue, tile_plan

    devices = list(devices) if devices else jax.local_devices()[:1]
    n = camera.width * camera.height
    n_tiles, size = tile_plan(n, tile_size, jax.device_count())
    P, me = cluster.num_processes, cluster.process_id
    mine = list(range(me, n_tiles, P))  # tile k to process k mod P
    per = math.ceil(n_tiles / P)
    block = np.zeros((per, size, 3), np.float32)  # [j]: tile me + P j
    placed = {d: jax.device_put((scene, camera), d) for d in devices}

    def run(k, device):
        sc, cam = placed[device]
        start, stride = jax.device_put((jnp_int(k), jnp_int(n_tiles)), device)
        return render_tile(sc, cam, settings, start, stride, size, seed)

    def collect(k, result):
        block[k // P] = result
        return len(range(k, n, n_tiles))

    start = time.perf_counter()
    with ClusterProgress(cluster, "render", n, sum(len(range(k, n, n_tiles)) for k in mine), "px", progress) as bar:
        if not work_queue(n_tiles, devices, run, collect, bar, jobs=mine):
            raise RenderInterrupted(np.zeros((camera.height, camera.width, 3), np.float32),
                                    np.zeros((camera.height, camera.width), bool))
    cluster.render_seconds["render"] = cluster.render_seconds.get("render", 0.0) + time.perf_counter() - start
    blocks = gather(cluster, "render", block)  # (P, per, size, 3)
    tiles = np.zeros((n_tiles, size, 3), np.float32)
    for k in range(n_tiles):
        tiles[k] = blocks[k % P, k // P]
    # tiles[k, j] is pixel k + T j: pixel order is the transpose.
    return tiles.transpose(1, 0, 2).reshape(-1, 3)[:n].reshape(camera.height, camera.width, 3)


def jnp_int(k):
    """``k`` as a JAX int32 scalar (for the gathers)."""
    import jax.numpy as jnp

    return jnp.int32(k)


def _antialias(scene, camera, settings, frame, cluster, seed, devices, progress):
    """The edge pixels' extra samples, batches dealt to processes; as ``parallel._antialias_tiles``."""
    import jax
    import jax.numpy as jnp

    from . import antialias
    from .parallel import RenderInterrupted, select_edge_pixels, supersample_tile, work_queue

    devices = list(devices) if devices else jax.local_devices()[:1]
    n = camera.width * camera.height
    frame_flat = np.asarray(frame, np.float32).reshape(n, 3)
    ids = np.flatnonzero(np.asarray(select_edge_pixels(jnp.asarray(frame), settings.aa))).astype(np.int32)
    B = min(antialias.batch_pixels(settings.aa, settings.chunk_size), n)
    padded = np.full(-(-ids.size // B) * B, n, np.int32)  # id n: padding, dropped
    padded[: ids.size] = ids
    n_batches = padded.size // B
    if n_batches == 0:  # every process sees the same frame, so all skip together
        return frame_flat.reshape(frame.shape)
    P, me = cluster.num_processes, cluster.process_id
    mine = list(range(me, n_batches, P))
    per = math.ceil(n_batches / P)
    block = np.zeros((per, B, 3), np.float32)
    placed = {d: jax.device_put((scene, camera), d) for d in devices}

    def run(k, device):
        sc, cam = placed[device]
        batch = padded[k * B : (k + 1) * B]
        own = frame_flat[np.minimum(batch, n - 1)]
        return supersample_tile(sc, cam, settings, *jax.device_put((batch, own), device), seed)

    def collect(k, result):
        block[k // P] = result
        return int((padded[k * B : (k + 1) * B] < n).sum())

    start = time.perf_counter()
    mine_px = sum(int((padded[k * B : (k + 1) * B] < n).sum()) for k in mine)
    with ClusterProgress(cluster, "anti-alias", ids.size, mine_px, "px", progress) as bar:
        if not work_queue(n_batches, devices, run, collect, bar, jobs=mine):
            raise RenderInterrupted(frame_flat.reshape(frame.shape), np.ones(frame.shape[:2], bool))
    cluster.render_seconds["anti-alias"] = cluster.render_seconds.get("anti-alias", 0.0) + time.perf_counter() - start
    blocks = gather(cluster, "anti-alias", block)
    flat = frame_flat.copy()
    for k in range(n_batches):
        batch = padded[k * B : (k + 1) * B]
        keep = batch < n
        flat[batch[keep]] = blocks[k % P, k // P][keep]
    return flat.reshape(frame.shape)


def render_frames(scene, cameras, settings, cluster: Cluster, *, seed: int = 0, batch: int = 1,
                  progress: bool = True) -> list[np.ndarray]:
    """Frames for a list of cameras, frame ``f`` on process ``f mod N`` in vmapped batches of
    ``batch``; every frame on every process afterwards."""
    from .parallel import render_batch, stack_cameras

    P, me = cluster.num_processes, cluster.process_id
    mine = [cameras[f] for f in range(me, len(cameras), P)]
    per = math.ceil(len(cameras) / P)
    h, w = cameras[0].height, cameras[0].width
    block = np.zeros((per, h, w, 3), np.float32)
    start = time.perf_counter()
    with ClusterProgress(cluster, "frames", len(cameras), len(mine), "frame", progress) as bar:
        for k in range(0, len(mine), batch):
            group = mine[k : k + batch]
            count = len(group)
            group += [group[-1]] * (batch - count)  # one static batch size: one executable
            block[k : k + count] = np.asarray(render_batch(scene, stack_cameras(group), settings, seed))[:count]
            bar.update(count)
    cluster.render_seconds["frames"] = cluster.render_seconds.get("frames", 0.0) + time.perf_counter() - start
    blocks = gather(cluster, "frames", block)
    return [blocks[f % P, f // P] for f in range(len(cameras))]
