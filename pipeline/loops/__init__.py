"""The training loops: one harness (:mod:`pipeline.loops.harness`) and one loop per family
(:mod:`pipeline.loops.imitation`, :mod:`pipeline.loops.rl`); :func:`pipeline.loops.train.train`
runs a run with its family's loop."""
