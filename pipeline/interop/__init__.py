"""Our worlds and our evaluation for outside code: an algorithm's world as a Gymnasium or TorchRL
env (:mod:`pipeline.interop.presets`, the Gymnasium ids' entry points) and the scoring of any
policy against a run's held-out protocol (:mod:`pipeline.interop.scoring`). docs/outside.md."""
