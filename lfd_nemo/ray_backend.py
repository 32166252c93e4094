"""Connecting to Ray: the optional `ray` extra, its settings and the cluster connection.

The single-machine path never imports this module's `ray`: `extract` and `label` import it
only when they are given `RayOptions`. Without the extra, `import_ray` raises an `InputError`
naming what to install (the CLI prints it as one line, exit code 2).

Used by `lfd_nemo.ray_train` (one Ray task per detector) and `lfd_nemo.ray_label` (a Ray
Data pipeline over a LeRobot dataset's episodes). docs/scaling.md shows a deployment.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from lfd_nemo.errors import InputError

INSTALL_HINT = "pip install 'lfd-nemo[ray]'"
VIDEO_MODES = ("auto", "path", "store")
#: Ray's settings for a local instance started here. Ray runs its workers at nice 15 so that
#: its own processes stay responsive; on a machine busy with other work that starves one of
#: a multi-thread job's OpenMP threads, and the job waits for it at every barrier. With one
#: of two cores busy, a `--ray-cpus 2` detector took 5.7x its idle time at nice 15 and 1.9x
#: at nice 0 (benchmarks/studies/ray_niceness). At nice 0 the workers share the CPU as
#: `extract` without Ray does. Idle workers are kept, not killed: Ray stops an idle worker
#: beyond one per CPU (a labelling actor needs one of its own after the detector jobs'), and a
#: worker stopped so can hang at exit with gRPC's thread-pool lifeguard spinning a core; the
#: raylet then started no worker for the actors and `label --ray` waited for ever (seen once
#: in the test suite, 2026-12-24). The kept workers exit with the instance.
LOCAL_SYSTEM_CONFIG = {"worker_niceness": 0, "kill_idle_workers_interval_ms": 0}

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RayOptions:
    """How to run on Ray.

    Attributes:
        address: The cluster to connect to (``ray.init(address=...)``: ``"auto"`` for the
            cluster this machine belongs to, ``"ray://head:10001"`` for Ray Client); None
            starts a local Ray instance (or connects to ``$RAY_ADDRESS``). When Ray is
            already initialised in this process, that instance is used as it is.
        cpus: CPUs reserved per detector job (or per labelling actor); also its torch and
            OpenMP threads, set inside the worker.
        videos: How the videos reach the workers: ``"path"`` (the cluster shares storage:
            each worker reads the driver's path and checks its digest), ``"store"`` (the
            driver puts the bytes in Ray's object store once per video), or ``"auto"``
            (``path`` when every node of the cluster is this machine, else ``store``).
        retries: How often a job whose worker died is run again (Ray's ``max_retries``).
        actors: Size of the labelling actor pool (None: the cluster's CPUs / `cpus`, at
            most one per episode).
    """

    address: str | None = None
    cpus: int = 1
    videos: str = "auto"
    retries: int = 3
    actors: int | None = None

    def __post_init__(self) -> None:
        if self.videos not in VIDEO_MODES:
            raise InputError(
                f"Ray video mode must be one of {', '.join(VIDEO_MODES)}, got {self.videos!r}"
            )
        if self.cpus < 1:
            raise InputError(f"CPUs per Ray job must be at least 1, got {self.cpus}")
        if self.retries < 0:
            raise InputError(f"Ray retries must be 0 or more, got {self.retries}")
        if self.actors is not None and self.actors < 1:
            raise InputError(f"Ray actors must be at least 1, got {self.actors}")


def import_ray() -> Any:
    """The `ray` module, or an `InputError` saying how to install it."""
    try:
        import ray
    except ImportError:
        raise InputError(f"running on Ray needs the 'ray' extra: {INSTALL_HINT}") from None
    return ray


@contextlib.contextmanager
def connect(options: RayOptions) -> Iterator[Any]:
    """The `ray` module, connected: to `options.address`, or a local instance started here.

    A Ray instance this process had already initialised is used and left running; one
    started here (`LOCAL_SYSTEM_CONFIG`) is shut down on exit.
    """
    ray = import_ray()
    started = own = False  # own: a fresh local instance, which no node will join
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"logging_level": logging.WARNING}
        if options.address is None and not os.environ.get("RAY_ADDRESS"):
            kwargs["include_dashboard"] = False  # a throw-away local instance
            kwargs["_system_config"] = LOCAL_SYSTEM_CONFIG
        try:
            own = _init(ray, options.address, kwargs)
        except ConnectionError as err:
            raise InputError(
                f"cannot connect to the Ray cluster at {options.address!r} ({err}): start it "
                f"with 'ray up cluster.yaml' or check the address"
            ) from None
        started = True
    try:
        _require_cpus(ray, options.cpus, fixed=own)
        yield ray
    finally:
        if started:
            ray.shutdown()


def _require_cpus(ray: Any, cpus: int, fixed: bool) -> None:
    """A job of `cpus` CPUs fits on some node, or Ray would wait for one for ever, silently.

    On the local instance started here (`fixed`: no node will join) that is an `InputError`
    naming the most there is; on a cluster a warning, since an autoscaler may add a node."""
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    most = max((int(n.get("Resources", {}).get("CPU", 0)) for n in nodes), default=0)
    if cpus <= most:
        return
    if fixed:
        raise InputError(
            f"--ray-cpus {cpus} is more than this machine's Ray instance has ({most} CPUs), "
            f"so no job could start: use --ray-cpus {most} or fewer"
        )
    logger.warning(
        "no node of the Ray cluster has %d CPUs (the most is %d): the jobs wait until one "
        "joins; lower --ray-cpus if none will",
        cpus,
        most,
    )


def _init(ray: Any, address: str | None, kwargs: dict[str, Any]) -> bool:
    """`ray.init`; without an address it joins a cluster that `ray start` runs here, and
    refuses settings for it (a ValueError): that one is joined without `LOCAL_SYSTEM_CONFIG`
    (any other ValueError is raised again by the second call). True: it started a fresh
    local instance (with `LOCAL_SYSTEM_CONFIG`)."""
    try:
        ray.init(address=address, **kwargs)
        return "_system_config" in kwargs
    except ValueError:
        if "_system_config" not in kwargs:
            raise
        logger.info("joining the Ray cluster running on this machine as it is")
        ray.init(address=address, **{k: v for k, v in kwargs.items() if k != "_system_config"})
        return False


def set_threads(n: int) -> None:
    """Inside a worker: `n` torch and OpenMP threads (Ray's defaults changed across versions)."""
    import torch

    os.environ["OMP_NUM_THREADS"] = str(n)
    torch.set_num_threads(n)


def single_machine(ray: Any) -> bool:
    """Whether every alive node of the cluster is this machine (so paths are shared)."""
    here = ray.util.get_node_ip_address()
    nodes = [n for n in ray.nodes() if n.get("Alive")]
    return bool(nodes) and all(n.get("NodeManagerAddress") == here for n in nodes)


__all__ = [
    "INSTALL_HINT",
    "LOCAL_SYSTEM_CONFIG",
    "RayOptions",
    "connect",
    "import_ray",
    "set_threads",
    "single_machine",
]
