"""``mghdata demo``: the main job end to end on the built-in simulator.

Record simulated expert flights, convert them to a LeRobot dataset, summarise
it, fit the GAN world model on it and score the model. Later stages (MGH
training, policy evaluation) add themselves here.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from mghdata.errors import BadArgumentError
from mghdata.outputs import check_output, remove_path


def run_demo(out: str | Path, samples: int = 2000, seed: int = 1, overwrite: bool = False,
             gan_epochs: int = 5) -> Iterator[str]:
    """Run the demo into ``out``; yields progress lines for the terminal."""
    from dataset_tools.info import format_info, info
    from eval.world_model import eval_homography
    from mghdata.lerobot_bridge import mcap_to_lerobot
    from mghdata.pilots import ExpertPilot
    from mghdata.recorder import RecordBudget, record
    from mghdata.vehicles.sim import SimConfig, SimQuad
    from train.gan import GanConfig, train

    if samples <= 0:
        raise BadArgumentError(f"--samples must be positive, got {samples}")
    out = Path(out)
    remove_path(check_output(out, overwrite))
    out.mkdir(parents=True)
    log = out / "flights" / "room.mcap"
    yield f"1/5 recording {samples} samples of simulated expert flight -> {log}"
    vehicle = SimQuad(SimConfig(camera_fps=5.0))  # one 320x240 frame per control tick keeps the demo light
    summary = record(vehicle, ExpertPilot(), log, RecordBudget(samples=samples), seed=seed)
    yield (f"    {summary.episodes} episodes, {summary.samples} samples, "
           f"expert success rate {summary.success_rate:.0%}")
    dataset = out / "datasets" / "room"
    yield f"2/5 converting to a LeRobot dataset (64x64 images) -> {dataset}"
    mcap_to_lerobot(log, dataset, image_size=64)
    yield "3/5 dataset summary"
    yield format_info(info(dataset))
    run = out / "runs" / "gan"
    yield f"4/5 training the GAN world model for {gan_epochs} epochs -> {run}"
    train(GanConfig(dataset=str(dataset), output=str(run), epochs=gan_epochs, seed=seed))
    report = out / "reports" / "gan"
    yield f"5/5 scoring it on the dataset (homography similarity, PSNR, drift) -> {report}"
    metrics = eval_homography([run], dataset, report, pairs=300)
    h = next(iter(metrics["models"].values()))["homography"]
    yield f"    homography error {h['error_mean']:.3f} ± {h['error_std']:.3f}"
    yield (f"done: open {log} in Foxglove; load {dataset} with lerobot's LeRobotDataset(repo_id, root=...); "
           f"open {report / 'report.html'}")
