"""``mghdata demo``: the main job end to end on the built-in simulator.

Record simulated expert flights, convert them to a LeRobot dataset, summarise
it, fit the GAN world model on it and score the model, train MGH (DDPG + HER +
the world model's transitions) on the dataset with a budget of real flights, and
fly the policy on held-out seeds.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from mghdata.errors import BadArgumentError
from mghdata.outputs import output_in_place


def run_demo(out: str | Path, samples: int = 2000, seed: int = 1, overwrite: bool = False,
             gan_epochs: int = 5, real_samples: int = 1000, mgh_options: dict | None = None) -> Iterator[str]:
    """Run the demo into ``out``; yields progress lines for the terminal."""
    if samples <= 0:
        raise BadArgumentError(f"--samples must be positive, got {samples}")
    out = Path(out)
    with output_in_place(out, overwrite):  # kept once complete: a failed demo leaves none (and the one it replaces)
        out.mkdir(parents=True)
        yield from _demo(out, samples, seed, gan_epochs, real_samples, mgh_options)


def _demo(out: Path, samples: int, seed: int, gan_epochs: int, real_samples: int,
          mgh_options: dict | None) -> Iterator[str]:
    from dataset_tools.info import format_info, info
    from eval.policy import eval_policy
    from eval.world_model import eval_homography, score_run
    from mghdata.lerobot.bridge import mcap_to_lerobot
    from mghdata.quadroom.pilots import ExpertPilot
    from mghdata.recorder import RecordBudget, record
    from mghdata.vehicles.sim import SimConfig, SimQuad
    from train.gan import GanConfig, train
    from train.mgh import MghConfig
    from train.mgh import train as train_mgh

    log = out / "flights" / "room.mcap"
    yield f"1/7 recording {samples} samples of simulated expert flight -> {log}"
    vehicle = SimQuad(SimConfig(camera_fps=5.0))  # one 320x240 frame per control tick keeps the demo light
    summary = record(vehicle, ExpertPilot(), log, RecordBudget(samples=samples), seed=seed)
    yield (f"    {summary.episodes} episodes, {summary.samples} samples, "
           f"expert success rate {summary.success_rate:.0%}")
    dataset = out / "datasets" / "room"
    yield f"2/7 converting to a LeRobot dataset (64x64 images) -> {dataset}"
    mcap_to_lerobot(log, dataset, image_size=64)
    yield "3/7 dataset summary"
    yield format_info(info(dataset))
    run = out / "runs" / "gan"
    yield f"4/7 training the GAN world model for {gan_epochs} epochs -> {run}"
    score_run(train(GanConfig(dataset=str(dataset), output=str(run), epochs=gan_epochs, seed=seed)))
    report = out / "reports" / "gan"
    yield f"5/7 scoring it on the dataset (homography similarity, PSNR, drift) -> {report}"
    metrics = eval_homography([run], dataset, report, pairs=300)
    h = next(iter(metrics["models"].values()))["homography"]
    yield f"    homography error {h['error_mean']:.3f} ± {h['error_std']:.3f}"
    policy_run = out / "runs" / "mgh"
    yield f"6/7 training MGH with {real_samples} real samples of simulated flight -> {policy_run}"
    train_mgh(MghConfig(dataset=str(dataset), output=str(policy_run), world_model=str(run),
                        real_samples=real_samples, seed=seed, **(mgh_options or {})))
    yield "7/7 flying the policy on held-out seeds"
    result = eval_policy(policy_run, episodes=20, out=out / "reports" / "mgh")
    yield (f"    success {result['success_rate']:.0%}, collision {result['collision_rate']:.0%} "
           f"(the expert's: {summary.success_rate:.0%})")
    yield (f"done: open {log} in Foxglove; load {dataset} with lerobot's LeRobotDataset(repo_id, root=...); "
           f"open {report / 'report.html'}; fly the policy: mghdata record --pilot policy:{policy_run} ...")
