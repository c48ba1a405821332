"""Where shards render: in this process, in a local process pool, or as Ray tasks.

Each executor takes the shards still to do and renders each with `render_shard`, which
writes atomically and records completion; so every executor can simply be rerun for what is
missing after a crash, and a lost worker costs only its shard.
"""
from __future__ import annotations

import os
import signal
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import multiprocessing as mp

from .config import DatasetConfig, config_to_dict

__all__ = ["run_local", "run_pool", "run_ray", "FAULT_ENV"]

#: Fault injection for recovery tests: a pool/Ray worker kills itself once, at shard N.
FAULT_ENV = "H2A_FAULT_KILL_SHARD"

_WORKER: dict = {}


def _maybe_die(shard, out: Path) -> None:
    target = os.environ.get(FAULT_ENV)
    if target is None or int(target) != shard.index:
        return
    marker = Path(out) / ".h2a" / f"fault-{shard.index}"
    if marker.exists():
        return
    marker.write_text("killed once")
    os.kill(os.getpid(), signal.SIGKILL)


def _clean_sys_path() -> None:
    """Drop Blender's script folders that a spawned child inherits from a parent that imported
    bpy: with them first on sys.path, `import bpy` finds Blender's inner `bpy` package, which
    needs the `_bpy` core that only the real module provides."""
    import sys

    marker = os.sep + "bpy" + os.sep
    sys.path[:] = [p for p in sys.path if not (marker in p and os.sep + "scripts" in p)]


def _setup(cfg_dict: dict, out: str, threads: int) -> dict:
    _clean_sys_path()
    from .blender_scene import H2AScene
    from .config import load_config
    from .plan import plan_frames

    cfg = load_config(cfg_dict, {"render": {"threads": threads}} if threads else None)
    return {"cfg": cfg, "table": plan_frames(cfg), "out": Path(out),
            "scene": H2AScene(cfg.render, cfg.camera.width, cfg.camera.height)}


def _pool_init(cfg_dict: dict, out: str, threads: int) -> None:
    _WORKER.update(_setup(cfg_dict, out, threads))


def _pool_run(shard) -> dict:
    from .generate import render_shard

    w = _WORKER
    _maybe_die(shard, w["out"])
    return render_shard(w["cfg"], w["table"], shard, w["out"], scene=w["scene"])


def run_local(cfg: DatasetConfig, table, todo, out: Path, bar=None) -> None:
    from .blender_scene import H2AScene
    from .generate import render_shard

    if not todo:
        return
    scene = H2AScene(cfg.render, cfg.camera.width, cfg.camera.height)
    try:
        for s in todo:
            render_shard(cfg, table, s, out, scene=scene, progress=bar.update if bar else None)
    finally:
        scene.close()


def run_pool(cfg: DatasetConfig, todo, out: Path, workers: int, retries: int = 2, bar=None, log=print) -> None:
    """W spawned processes, each Cycles with its share of the cores, restarted every
    `render.restart_every_shards` shards (Blender grows over long loops). A worker that dies
    breaks the pool: the pool is rebuilt and only the unfinished shards are submitted again."""
    from .generate import _done

    threads = max(1, (os.cpu_count() or 1) // workers)
    pending = list(todo)
    for attempt in range(retries + 1):
        if not pending:
            return
        ctx = mp.get_context("spawn")
        try:
            with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_pool_init,
                                     initargs=(config_to_dict(cfg), str(out), threads),
                                     max_tasks_per_child=cfg.render.restart_every_shards) as ex:
                futures = {ex.submit(_pool_run, s): s for s in pending}
                for fut in as_completed(futures):
                    rec = fut.result()
                    if bar:
                        bar.update(rec["num_frames"])
        except BrokenProcessPool:
            pending = [s for s in pending if _done(out, s) is None]
            log(f"h2a generate: a render worker died; retrying {len(pending)} unfinished shard(s) "
                f"(attempt {attempt + 1} of {retries})")
            continue
        pending = [s for s in pending if _done(out, s) is None]
    if pending:
        raise RuntimeError(f"{len(pending)} shard(s) failed after {retries} retries: "
                           + ", ".join(s.relpath for s in pending))


def run_ray(cfg: DatasetConfig, todo, out: Path, address: str | None = None, retries: int = 2, bar=None,
            cpus_per_task: int | None = None) -> None:
    """One Ray task per shard on an existing cluster (or a local one when address is None).

    The output folder must be shared storage visible to every node. Ray retries a task whose
    worker died (max_retries) and one that raised (retry_exceptions)."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError("the Ray executor needs the 'ray' extra: pip install 'h2a-dataset[ray]'") from exc
    started = False
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        cpus = cpus_per_task or max(1, int(ray.cluster_resources().get("CPU", 1)) // max(1, len(todo)) or 1)

        @ray.remote(num_cpus=cpus, max_retries=retries, retry_exceptions=True)
        def render_task(cfg_dict, out_s, shard):
            w = _setup(cfg_dict, out_s, cpus)
            _maybe_die(shard, w["out"])
            from .generate import render_shard

            try:
                return render_shard(w["cfg"], w["table"], shard, w["out"], scene=w["scene"])
            finally:
                w["scene"].close()

        cfg_dict = config_to_dict(cfg)
        refs = [render_task.remote(cfg_dict, str(Path(out).resolve()), s) for s in todo]
        while refs:
            done, refs = ray.wait(refs, num_returns=1)
            rec = ray.get(done[0])
            if bar:
                bar.update(rec["num_frames"])
    finally:
        if started:
            ray.shutdown()
