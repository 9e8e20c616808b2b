"""The seed ranges of the paper config's episodes: each role draws from its own range, so that no
episode is both learned from and reported.

=============  ======================  ==============================================================
range          seeds                   used by
=============  ======================  ==============================================================
`TRAINING`     0 .. 999,999            expert datasets (`python -m imitation generate`)
`TEST`         10,000 .. 10,099        the default evaluation episodes (`benchmarks main`, exp1-4)
`DAGGER`       1,000,000 .. 1,099,999  DAgger's rollouts
`RL_TRAINING`  1,100,000 .. 1,999,999  the episodes PPO trains on (`python -m imitation rl`)
`VALIDATION`   2,000,000 .. 2,999,999  DAgger's round choice, the action gain, analyses
`SELECTION`    3,000,000 .. 3,999,999  spent: once used to choose between shipped models
`HELD_OUT`     4,000,000 .. 4,999,999  the headline figures, never used to train or choose
`LARGE_TEST`   5,000,000 .. 5,999,999  the saved test worlds of ``coverage_env/CoverageControl-v0``
=============  ======================  ==============================================================

`TEST` lies inside `TRAINING`'s span: the shipped datasets use 0 .. 3,999 and 100,000 .. 263,999,
and the experiment runner refuses to train on seeds that overlap its evaluation seeds
(`check_disjoint`).

Every command that draws seeds (``python -m imitation generate/train/dagger/rl/gain``,
``python -m benchmarks main``) passes the ranges it will use to `check_seed_use` before any work:
the ranges it learns from, chooses on and reports on must be disjoint from each other, the ranges it
learns from must stay out of `NOT_LEARNED_FROM`, the ranges it chooses on out of `REPORTED`, and
the ranges it chooses or reports on out of those the models it starts from or evaluates were
trained or chosen on.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass


@dataclass(frozen=True)
class SeedRange:
    """Seeds ``first .. first + size - 1`` of one role."""

    name: str
    first: int
    size: int

    def seeds(self, count: int | None = None, offset: int = 0) -> range:
        """The first `count` seeds (all by default) from `offset` on; `ValueError` past the range."""
        count = self.size - offset if count is None else count
        if offset < 0 or count < 0 or offset + count > self.size:
            raise ValueError(f"{self.name} seeds hold {self.size}: cannot take {count} from offset {offset}")
        return range(self.first + offset, self.first + offset + count)

    def cycle(self, start: int, count: int, skip: int = 0) -> list[range]:
        """The `count` seeds after the first `skip` from `start` on, going round the range (past its
        last seed comes its first): one range, or two where they wrap, or the whole range where
        `count` covers it. `ValueError` for a `start` outside the range."""
        last = self.first + self.size - 1
        if not self.first <= start <= last:
            raise ValueError(f"seed {start} is not one of the {self.name} seeds {self.first}..{last}")
        if count >= self.size:
            return [self.seeds()]
        offset = (start - self.first + skip) % self.size
        if offset + count <= self.size:
            return [self.seeds(count, offset)]
        return [self.seeds(offset=offset), self.seeds(offset + count - self.size)]


TRAINING = SeedRange("training", 0, 1_000_000)
TEST = SeedRange("test", 10_000, 100)
DAGGER = SeedRange("dagger", 1_000_000, 100_000)
RL_TRAINING = SeedRange("rl training", 1_100_000, 900_000)
VALIDATION = SeedRange("validation", 2_000_000, 1_000_000)
SELECTION = SeedRange("selection", 3_000_000, 1_000_000)
HELD_OUT = SeedRange("held-out", 4_000_000, 1_000_000)
LARGE_TEST = SeedRange("large-world test", 5_000_000, 1_000_000)


def check_disjoint(**ranges: range) -> None:
    """`ValueError` naming the first two of the named seed ranges that share a seed."""
    named = [(name, seeds) for name, seeds in ranges.items() if len(seeds)]
    for i, (name, seeds) in enumerate(named):
        for other, others in named[i + 1:]:
            if seeds.start < others.stop and others.start < seeds.stop:
                raise ValueError(f"{name} seeds {seeds.start}..{seeds.stop - 1} overlap the {other} seeds "
                                 f"{others.start}..{others.stop - 1}: choose other first seeds")


#: The roles whose episodes are only ever reported: no command learns from them or chooses on them.
REPORTED = (TEST, HELD_OUT, LARGE_TEST)
#: The roles no command learns from: the reported ones and those that choose between models.
NOT_LEARNED_FROM = (VALIDATION, SELECTION, *REPORTED)


def check_seed_use(learning: Mapping[str, range], choosing: Mapping[str, range] | None = None,
                   learned: Mapping[str, range] | None = None, reporting: Mapping[str, range] | None = None) -> None:
    """The seed discipline of a command, checked before it does any work; `ValueError` naming the
    two overlapping ranges (`check_disjoint`).

    `learning`: the named ranges whose episodes the command learns from (expert data, rollouts,
    PPO's episodes); `choosing`: those it selects a model or a setting on (validation); `reporting`:
    those whose results it reports (evaluations); `learned`: those the models it starts from or
    evaluates were trained or chosen on (their checkpoints' records). The ranges of `learning`,
    `choosing` and `reporting` are pairwise disjoint; those of `learning` avoid `NOT_LEARNED_FROM`,
    those of `choosing` avoid `REPORTED` and `learned`, those of `reporting` avoid `learned`.
    """
    choosing, learned, reporting = dict(choosing or {}), dict(learned or {}), dict(reporting or {})
    clash = sorted((set(learning) | set(learned)) & (set(choosing) | set(reporting)) | set(choosing) & set(reporting))
    if clash:
        raise ValueError(f"seed ranges named {clash} are given two roles")
    check_disjoint(**learning, **choosing, **reporting)
    reserved = {role.name: (f"reserved {role.name}", role.seeds()) for role in NOT_LEARNED_FROM}
    for name, seeds in learning.items():
        for other, others in reserved.values():
            check_disjoint(**{name: seeds, other: others})
    for name, seeds in choosing.items():
        for other, others in [reserved[role.name] for role in REPORTED] + list(learned.items()):
            check_disjoint(**{name: seeds, other: others})
    for name, seeds in reporting.items():
        for other, others in learned.items():
            check_disjoint(**{name: seeds, other: others})
