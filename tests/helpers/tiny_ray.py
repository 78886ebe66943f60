"""Tiny Ray-backed agent nodes shared by the Ray node and cluster tests (``nodes.backend=ray``,
16x32 views, 2-second runs)."""

from collectors import make_dataset
from pipeline.build import networks, parts
from pipeline.config.resolve import make_config

TINY = {"image_size": "16,32", "time_limit": "2", "nodes.backend": "ray"}


def newest_version(dataset, node: int | None = None) -> int:
    rows = dataset[: len(dataset)]
    versions = rows["policy_version"] if node is None else rows["policy_version"][
        rows["node_id"] == node]
    return int(versions.max()) if versions.numel() else -1


def imitation_nodes(tmp_path, **options):
    cfg = make_config("mindagger", {**TINY, "nodes": "2", **options})
    kind, opts = networks.network_spec(cfg)
    schedule, write_filter = parts.schedule_and_filter(cfg)
    dataset = make_dataset(tmp_path, cfg.observed_size, write_filter=write_filter,
                           capacity=20_000, seed=0)
    policy = parts.PolicyFactory(cfg, "nodes", schedule).wrap(networks.build_network(kind, opts))
    return cfg, dataset, parts.agent_nodes(cfg, policy, dataset, seed=0)
