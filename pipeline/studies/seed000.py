"""Seed 000's experiments as studies: Figure 5 (static block types) and Figures 6-8 (random
block types), MinDagger against DAgger, Expert MinDagger and Deep Active DAgger, each under two
protocols — ``paper`` (seed 000's settings as written) and ``ours`` (the presets of today).

Seed 000 = "Asynchronous Data Aggregation for Training End to End Visual Control Networks"
(``../shared/seeds/000_*``; section numbers below are its own). The superscript 3 after
"α = 0.975^t" (§5) and after Deep Active DAgger's "β = 0.9" is its footnote 3 ("Found via a grid
search on the hyper-parameter space"), not an exponent.
"""

from __future__ import annotations

from pipeline.studies.spec import Evaluation, PaperClaim, Protocol, StudySpec, Variant

#: Seed 000 decays α once per pass through its 20 training mazes (§5: "t is the number of
#: times the agent has run through a maze"); with one node our DAgger schedule decays β after
#: each agent run, so the same α per pass is this factor per run (β = 0.975^(runs/20)).
PER_RUN_0975 = 0.975 ** (1 / 20)

PAPER = Protocol(
    "paper", "seed 000's settings as written (§4, §5)",
    options={
        "net.compass": False,            # §4: the network sees a 3x60x160 image only
        "world.image_size": (120, 160),  # §4: 120x160 RGB, cropped to the bottom 60x160
        "world.crop_bottom": True,
        "world.train_suite": "course-train",  # §5: 20 static training mazes
        "world.spawn_anywhere": 0.0,     # §5: every run starts at the maze's start
        "world.speed_action": True,      # §4: speed = the softmax value of the chosen action
        "world.time_limit": 30.0,        # §4: the goal in under 30 seconds
        "schedule.alpha_decay": 0.975,   # §5: alpha = 0.975^t
        "schedule.alpha_pass_runs": 20,  # t counts passes through the 20 mazes
        "schedule.entropy_threshold": 0.9,  # §5: Deep Active DAgger's beta = 0.9
        "replay.keep_margin": 0.0,       # Algorithm 1: the states where pi_t != pi_n only
        "replay.keep_agreeing": 0.0,
        "nodes.collect_fraction": 1.0,   # §3: the nodes collect while the learner trains
        "net.mirror": False,             # §4 names no augmentation
        "net.jitter": 0.0,
        "budget.agent_runs": 600,        # §5: 30 iterations through the 20 training mazes
    },
    # §5: "[DAgger] is similar to Algorithm 1 except every state ... is collected": the same
    # alpha mixture, written in our DAgger's beta options.
    per_algo={"dagger": {"schedule.beta0": 1.0, "schedule.beta_decay": PER_RUN_0975,
                         "schedule.beta_pass_runs": 0}},
    choices={
        "budget.minutes": "17 minutes or 30 passes (600 agent runs), whichever comes first: "
                          "seed 000 gives passes, not time; 17 minutes is our budget",
        "net.dropout": "0.1: seed 000 uses spatial dropout (§4) without a rate",
        "optim.*": "Adam at 1e-3 with cosine decay, batch 64: seed 000 names no optimiser",
        "world.test_suite": "course-test-100, one episode a course: seed 000 tests on 10 mazes",
        "nodes.count": "1 node beside the learner: seed 000 does not say how many it ran; "
                       "2 cores here",
    })

OURS = Protocol("ours", "today's presets (pipeline/config/algorithms.py), nothing changed")

VARIANTS = tuple(Variant(a, a) for a in
                 ("mindagger", "dagger", "expert-mindagger", "active-dagger"))

#: Every run of both studies: the weights of each in-run evaluation are kept (the
#: success-vs-minutes curves), no videos (they cost the evaluation's CPU, nothing else).
_EVERY_RUN = {"eval.keep_weights": True, "eval.video": False, "log.progress": False}

#: What in our worlds differs from seed 000's Minecraft (printed on both pages).
DIFFERENCES = (
    "Time: Malmo runs each Minecraft mission in real time (the goal within 30 seconds, §4), "
    "so the seed's learner trained through every mission; our worlds run faster than real "
    "time (one node here finished 31-76 agent runs a minute), so `paper`'s 600 agent runs end "
    "after 8-17 minutes with 4,400-7,200 learner updates, against 40,000-66,000 in `ours`' 17 "
    "minutes. Seed 000 reports no update count. A learner that has fit less of its dataset "
    "could favour DAgger, which keeps every state, over MinDagger, which keeps the hard ones.",
    "Determinism: Minecraft through Malmo is non-deterministic (an asynchronous link with "
    "inconsistent execution and observation rates, §4), which is what gives Expert MinDagger "
    "(α = 1) 'a large set of varied guiding trajectories' (§5). Our physics is deterministic "
    "and `paper` starts every run at the maze's start, so with α = 1 each pass repeats the "
    "same 20 expert paths (`ours` spawns half its runs anywhere).",
    "Block types: in Minecraft a block type also changes how the agent moves across it (§4), "
    "and the random setting samples 69 of them (§5.2); our random textures change the look "
    "only (ice and mud are cells of a layout, the same in every pass), drawn from the "
    "training split of our wall and floor pools, so a random block changes less here than "
    "in the seed's world.",
    "Evaluation: seed 000 plots the mean over its 10 test mazes after every pass (Figures "
    "5-6) and prints no final rate; we score the final weights once on each of 100 held-out "
    "courses (the kept weights for the minutes curve), so its figures are read off its plots, "
    "not compared number for number.",
    "Parallelism: seed 000 does not say how many agent nodes it ran; here one node runs "
    "beside the learner on 2 cores.",
)

STATIC = StudySpec(
    "seed000-static", "MinDagger against DAgger, Expert MinDagger and Deep Active DAgger, "
    "static block types (seed 000, Figure 5)", "000", VARIANTS, (PAPER, OURS),
    (Evaluation("held-out courses", "course-test-100"),),
    options=_EVERY_RUN, curve=("mindagger", "dagger"),
    paper=(PaperClaim("MinDagger outperforms DAgger while collecting about 17 % of the data "
                      "DAgger collects", "§5.1, Figure 5", ("mindagger", "dagger")),
           PaperClaim("MinDagger above Expert MinDagger: letting the network take control "
                      "helps", "§5.1, Figure 5", ("mindagger", "expert-mindagger")),
           PaperClaim("Deep Active DAgger fails to learn a sufficient policy even after 10 "
                      "runs through each training maze", "§5.1, Figure 5", ("active-dagger",)),
           PaperClaim("no success rate is printed: Figure 5 plots success, distance to the goal "
                      "and decision accuracy per pass on 10 test mazes", "§5.1")),
    headline="000, MinDagger in the mazes", differences=DIFFERENCES,
    # Its records of 2026-12-24 predate recorded speeds. That host ran these runs 5-7x faster
    # than 2026-12-25's (11-12/s) and its step was not read; 2026-12-21's host, whose runs were
    # slower than 2026-12-24's, read 21.5/s (benchmarks/bench_losses.py): their least speed.
    unrecorded_speed=21.5)

RANDOM = StudySpec(
    "seed000-random", "The same four with random block types, evaluated on held-out "
    "textures and on the static look (seed 000, Figures 6-8)", "000", VARIANTS,
    (PAPER, OURS),
    (Evaluation("held-out textures", "course-test-100",
                options={"world.test_textures": "heldout"}),
     Evaluation("static textures", "course-test-100",
                options={"world.test_textures": "static"})),
    options={**_EVERY_RUN, "world.textures": "random"},
    paper=(PaperClaim("only MinDagger reaches the goal in every test maze (after 28 "
                      "iterations); no other method does in under 30", "§5.2, Figure 6",
                      ("mindagger", "dagger", "expert-mindagger")),
           PaperClaim("MinDagger strong with about 60,000 states; DAgger needed more than "
                      "200,000 before it returned strong results", "§5.2, Figure 8", ("mindagger", "dagger")),
           PaperClaim("MinDagger kept under 30 % of the states it visited", "§5.2",
                      ("mindagger",)),
           PaperClaim("Deep Active DAgger collected fewer than 1,000 states in 30 runs and "
                      "performed poorly", "§5.2, Figure 6", ("active-dagger",))),
    differences=DIFFERENCES)
