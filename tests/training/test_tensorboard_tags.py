"""TensorBoard scalars carry Stable-Baselines3's tag names (``train/``, ``rollout/``, ``time/``)."""

from __future__ import annotations

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from ballplate.training.train import METRIC_FIELDS, TENSORBOARD_TAGS


def test_every_metric_has_an_sb3_style_tag() -> None:
    assert set(TENSORBOARD_TAGS) == set(METRIC_FIELDS) - {"env_step"}
    assert {t.split("/")[0] for t in TENSORBOARD_TAGS.values()} == {"train", "rollout", "time",
                                                                    "eval"}
    assert len(set(TENSORBOARD_TAGS.values())) == len(TENSORBOARD_TAGS)


def test_a_run_writes_the_sb3_tags(tiny_run) -> None:
    events = EventAccumulator(str(tiny_run / "tensorboard"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    for tag in ("train/actor_loss", "train/critic_loss", "train/ent_coef", "rollout/ep_rew_mean",
                "rollout/ep_len_mean", "time/fps"):
        assert tag in tags, sorted(tags)
    assert not [t for t in tags if "/" not in t]  # no flat tags left
    steps = [e.step for e in events.Scalars("time/fps")]
    assert steps == sorted(steps) and steps[-1] == 400  # x axis: environment steps
