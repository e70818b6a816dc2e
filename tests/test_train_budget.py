"""A time budget ends training by its deadline, its cosine ending with it, and changes
nothing in a run that fits."""

from __future__ import annotations

import csv
import dataclasses
import itertools
import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from leader.errors import ConfigError
from leader.train import train
from leader.train.budget import TimeBudget
from leader.train.schedule import CosineTimeline, cosine_factor, make_schedule
from leader.train.trainer import TrainExtras
from tests.test_train import PRE, _config, samples  # noqa: F401  (samples: a fixture)


def _plain(step: int, total: int, warmup: int, final: float) -> float:
    """The cosine schedule written out: linear warm-up, then a cosine over the rest."""
    if step < warmup:
        return (step + 1) / warmup
    progress = min(1.0, (step - warmup) / max(1, total - warmup))
    return final + (1 - final) * 0.5 * (1 + math.cos(math.pi * progress))


@given(total=st.integers(2, 400), warmup=st.integers(0, 50), final=st.sampled_from([0.0, 0.1]))
def test_an_unmoved_timeline_is_the_plain_cosine_bit_for_bit(total, warmup, final):
    timeline = CosineTimeline(total, warmup)
    for step in range(total + 2):
        assert cosine_factor(step, total, warmup, final, timeline) == \
            _plain(step, total, warmup, final)


@given(total=st.integers(20, 400), warmup=st.integers(0, 10), data=st.data())
def test_a_moved_end_keeps_the_rate_and_reaches_the_final_rate_there(total, warmup, data):
    at = data.draw(st.integers(warmup + 1, total - 2))
    end = data.draw(st.integers(at + 1, total - 1))
    timeline = CosineTimeline(total, warmup)
    before = [cosine_factor(s, total, warmup, 0.1, timeline) for s in range(at + 1)]
    timeline.end_at(at, end)
    after = [cosine_factor(s, total, warmup, 0.1, timeline) for s in range(at, end + 1)]
    assert after[0] == before[-1]  # the rate of the step the end moved at is kept
    assert all(b <= a + 1e-15 for a, b in itertools.pairwise(after))  # still falls
    assert after[-1] == pytest.approx(0.1, abs=1e-12)  # the final rate at the new end
    assert after[-2] > 0.1 + 1e-12 or end == at + 1  # and not before it
    # and it falls faster than the plain cosine would from there
    assert after[-2] < cosine_factor(end - 1, total, warmup, 0.1) or end == at + 1


def test_the_step_schedule_decays_once_per_epoch():
    param = torch.zeros(1, requires_grad=True)
    opt = torch.optim.SGD([param], lr=1.0)
    sched = make_schedule("step", opt, gamma=0.5, total_steps=10, warmup_steps=0,
                          final_ratio=0.0)
    assert sched.per == "epoch" and sched.timeline is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        sched.per = "step"
    lrs = []
    for _ in range(3):  # one scheduler step per epoch
        lrs.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.scheduler.step()
    assert lrs == [1.0, 0.5, 0.25]
    with pytest.raises(ConfigError, match="schedule"):
        make_schedule("linear", opt, gamma=0.5, total_steps=10, warmup_steps=0,
                      final_ratio=0.0)


class _Clock:
    """One second per reading."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        self.t += 1.0
        return self.t


def test_the_budget_times_a_whole_epoch_after_the_first_then_fits_that_rate():
    clock = _Clock()
    budget = TimeBudget(10.0, clock)
    assert budget.last_step(1, 100) == 100  # t=1: no rate yet
    budget.mark(2)  # t=2: the first epoch ends
    assert budget.last_step(3, 100) == 100  # t=3: the second epoch is not whole yet
    budget.mark(10)  # t=4
    budget.mark(20)  # a third mark is ignored: the rate runs from the first one
    assert budget.last_step(14, 100) == 14 + math.floor((10 - 5) / (3 / 12))  # t=5: 1/4 s
    assert budget.last_step(15, 20) == 20  # never more than planned
    clock.t = 50.0
    assert budget.last_step(17, 100) == 17  # past the deadline: stop now
    reserved = TimeBudget(10.0, _Clock(), reserve_steps=8)
    reserved.mark(2)  # t=1
    reserved.mark(10)  # t=2
    # t=3: 1/6 s a step, 7 s left: 42 steps' time, 8 of them kept for what follows
    assert reserved.last_step(14, 100) == 14 + 42 - 8
    with pytest.raises(ConfigError, match="time budget"):
        TimeBudget.from_now(0.0)
    assert TimeBudget.from_now(0.5, _Clock()).deadline == 1.5  # any positive budget, from now
    at_deadline = TimeBudget(2.0, _Clock())
    assert at_deadline.last_step(1, 100) == 100  # t=1
    assert at_deadline.last_step(2, 100) == 2  # t=2: the deadline itself stops, rate or none
    one_step_epochs = TimeBudget(10.0, _Clock())
    one_step_epochs.mark(1)  # t=1
    one_step_epochs.mark(2)  # t=2
    assert one_step_epochs.last_step(2, 100) == 2 + 3  # t=3: 2 s for the one step since t=1


def _lrs(run_dir) -> list[float]:
    with open(run_dir / "metrics.csv", newline="") as f:
        return [float(r["lr"]) for r in csv.DictReader(f) if r["kind"] == "step"]


def test_a_budget_that_fits_changes_nothing(samples, tmp_path):  # noqa: F811
    s, center = samples
    cfg = _config(epochs=3, schedule="cosine", warmup_steps=1)
    plain = train(cfg, s, PRE, center, tmp_path / "plain", progress=False)
    budgeted = train(cfg, s, PRE, center, tmp_path / "budget", progress=False,
                     extras=TrainExtras(budget=TimeBudget.from_now(3600.0)))
    assert budgeted.steps == plain.steps == budgeted.planned_steps == 6
    assert budgeted.losses == plain.losses
    for (k, a), b in zip(plain.model.state_dict().items(),
                         budgeted.model.state_dict().values(), strict=True):
        assert torch.equal(a, b), k


def test_a_binding_budget_ends_the_run_and_its_cosine_early(samples, tmp_path):  # noqa: F811
    """3 scans in batches of 2: 2 steps an epoch, 20 planned. The clock reads 1 s per call
    (one per step, one per mark), ~1 s a step: the deadline of 16 s ends the run early."""
    s, center = samples
    cfg = _config(epochs=10, schedule="cosine", warmup_steps=1)
    clock = _Clock()
    result = train(cfg, s, PRE, center, tmp_path, progress=False,
                   extras=TrainExtras(budget=TimeBudget(16.0, clock)))
    assert result.planned_steps == 20 and 10 <= result.steps < 16, result.steps
    assert clock.t <= 16.0  # it stopped by the deadline
    lrs = _lrs(tmp_path)
    assert all(b <= a for a, b in itertools.pairwise(lrs[1:]))  # the cosine still falls
    plain = [cfg.lr * _plain(i, 20, 1, 0.0) for i in range(len(lrs))]
    assert lrs[:5] == pytest.approx(plain[:5], rel=1e-5)  # untouched until an epoch is timed
    assert lrs[-1] < 0.4 * plain[-1]  # then compressed to end with the run


class _InterruptError(Exception):
    pass


def test_a_resumed_run_keeps_the_end_its_budget_set(samples, tmp_path):  # noqa: F811
    """Interrupted inside step 9 (the clock raises at its 12th reading), then resumed without
    a budget: the run still ends where the budget had set its end, with the weights of one
    uninterrupted run."""
    s, center = samples
    cfg = _config(epochs=10, schedule="cosine", warmup_steps=1, checkpoint_every=1)
    straight = train(cfg, s, PRE, center, tmp_path / "a", progress=False,
                     extras=TrainExtras(budget=TimeBudget(16.0, _Clock())))
    assert straight.steps < straight.planned_steps

    inner = _Clock()

    def clock() -> float:
        if inner.t >= 11:
            raise _InterruptError
        return inner()

    with pytest.raises(_InterruptError):
        train(cfg, s, PRE, center, tmp_path / "b", progress=False,
              extras=TrainExtras(budget=TimeBudget(16.0, clock)))
    resumed = train(cfg, s, PRE, center, tmp_path / "b", progress=False)
    assert (resumed.steps, resumed.planned_steps) == (straight.steps, 20)
    assert resumed.losses == straight.losses
    for (k, a), b in zip(straight.model.state_dict().items(),
                         resumed.model.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
