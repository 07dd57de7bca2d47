"""Where every random number of a training run comes from: one ``SeedSequence`` per stream.

A run is a function of ``TrainConfig.seed`` (and the number of collectors) alone because
each consumer draws from its own stream of ``SeedSequence([seed, stream, ...])``:

* episode reset seeds, by :func:`episode_seed`: training episodes (:data:`STREAM_TRAIN`),
  the trainer's per-epoch evaluation (:data:`STREAM_EVAL_IN_TRAINING`) and ``esdrl eval``
  (:data:`STREAM_EVAL`), disjoint so that no evaluation replays a training episode;
* the learner's generator (:data:`STREAM_LEARNER`): replay sampling, HER relabelling and,
  in-process, exploration noise;
* collector j's exploration generator (:data:`STREAM_COLLECTOR`, j).

Network initialisation comes from ``torch.manual_seed(seed)``. Nothing here is a module of
the trainer's or the collectors': both import it, and neither imports the other for it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "SEED_MAX",
    "STREAM_COLLECTOR",
    "STREAM_EVAL",
    "STREAM_EVAL_IN_TRAINING",
    "STREAM_LEARNER",
    "STREAM_TRAIN",
    "check_seed",
    "collector_rng_states",
    "episode_seed",
    "learner_rng",
]

#: The largest seed anywhere in esdrl (``SeedSequence`` takes more, Gymnasium's ``reset``
#: and NumPy's legacy seeding do not): every seed option is checked against it here.
SEED_MAX = 2**32 - 1


def check_seed(name: str, value: object) -> int:
    """A seed: an integer in [0, :data:`SEED_MAX`]; else a ValueError naming ``name`` (an
    option such as ``--seed``, or a field) and the value."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= SEED_MAX:
        raise ValueError(f"{name} {value!r}: must be an integer in [0, {SEED_MAX}]")
    return value


STREAM_TRAIN, STREAM_EVAL_IN_TRAINING, STREAM_EVAL = 0, 1, 2
#: Collector j's exploration generator is ``SeedSequence([seed, STREAM_COLLECTOR, j])``.
STREAM_COLLECTOR = 98
#: The learner's generator: replay sampling, relabelling, in-process exploration.
STREAM_LEARNER = 99


def episode_seed(seed: int, stream: int, *index: int) -> int:
    """Reset seed of one episode: training, in-training evaluation and ``esdrl eval``
    draw from disjoint streams of one ``SeedSequence``, so evaluation never replays a
    training episode (up to a 2**-32 collision chance)."""
    return int(np.random.SeedSequence([seed, stream, *index]).generate_state(1)[0])


def learner_rng(seed: int) -> np.random.Generator:
    """The learner's generator at the start of a run."""
    return np.random.default_rng(np.random.SeedSequence([seed, STREAM_LEARNER]))


def collector_rng_states(seed: int, collectors: int) -> list[dict[str, Any]]:
    """The collectors' exploration generators' states at the start of a run."""
    return [dict(np.random.default_rng(np.random.SeedSequence([seed, STREAM_COLLECTOR, j]))
                 .bit_generator.state) for j in range(collectors)]
