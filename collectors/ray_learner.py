"""The learner's GPUs in a Ray cluster (``ray.num_gpus_learner``).

The learner is the driver process (it holds the dataset, the optimiser and the checkpoint), not
a Ray task, so Ray would not count the GPUs it trains on; :class:`LearnerGpus` reserves them on
the learner's own machine for the run, and tells the learner which CUDA device to train on.
"""

from __future__ import annotations

import os

from collectors.ray_cluster import connect, on_this_machine, ray_module


class LearnerGpus:
    """GPUs of the learner's machine held in the Ray cluster for the run, so its scheduler
    gives them to no node or other job: an actor pinned to this machine holds them.

    Args:
        count: GPUs to hold.
        address: the Ray cluster to join first, if this process has not ('local': start one
            here; 'auto'; 'host:port'); :meth:`release` leaves what this joined.
        timeout: seconds to wait for Ray to grant them.

    ``devices``: the CUDA indices of this process (the learner) for the GPUs Ray granted.
    """

    def __init__(self, count: int, address: str = "local", timeout: float = 60.0):
        self._owns_ray, self.actor = connect(address), None
        try:
            self.granted = self._reserve(count, timeout)
            self.devices = _cuda_indices(self.granted)
            if not self.devices:
                raise RuntimeError(
                    f"ray.num_gpus_learner={count}: Ray granted GPU(s) {self.granted}, which "
                    f"this process does not see (CUDA_VISIBLE_DEVICES="
                    f"{os.environ.get('CUDA_VISIBLE_DEVICES')}); start the learner with the "
                    "raylet's devices visible")
        except BaseException:
            self.release()
            raise

    def _reserve(self, count: int, timeout: float) -> list[str]:
        """Start the holder on this machine; Ray's ids of the GPUs it got."""
        ray = ray_module()
        holder = ray.remote(num_cpus=0, num_gpus=count)(_holder_class()).options(
            scheduling_strategy=on_this_machine())
        self.actor = holder.remote()
        ready, _ = ray.wait([self.actor.ids.remote()], timeout=timeout)
        try:
            if not ready:
                raise TimeoutError(f"not within {timeout:.0f} s")
            return [str(i) for i in ray.get(ready[0])]
        except (TimeoutError, ray.exceptions.RayError) as err:
            free = ray.available_resources().get("GPU", 0)
            why = str(err).strip().splitlines()[0]
            raise RuntimeError(
                f"ray.num_gpus_learner={count}: the learner's Ray node did not grant {count} "
                f"GPU(s) ({why}; {free:g} free in the whole cluster); start its raylet with "
                "them (ray start --head --num-gpus=N) or lower the count") from None

    def release(self) -> None:
        """Give the GPUs back, and leave the cluster if this reservation joined it."""
        ray = ray_module()
        if self.actor is not None and ray.is_initialized():
            ray.kill(self.actor)
        self.actor = None
        if self._owns_ray:
            self._owns_ray = False
            ray.shutdown()


def _holder_class():
    """The holder's class, made here so that Ray ships it by value: its actor then starts
    without importing this package (torch, TorchRL), in seconds on a loaded machine."""

    class GpuHolder:
        def ids(self):
            import ray

            return ray.get_gpu_ids()

        def node(self):
            import ray

            return ray.get_runtime_context().get_node_id()

    return GpuHolder


def _cuda_indices(granted: list[str]) -> list[int]:
    """Ray's GPU ids are the raylet's device ids; this process numbers its visible ones."""
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    if not visible:
        return [int(i) for i in granted]
    order = [v.strip() for v in visible.split(",")]
    return [order.index(i) for i in granted if i in order]
