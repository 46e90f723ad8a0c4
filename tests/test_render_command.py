"""``tirl-phys render DIR``: re-render a saved run's video (3d and dots), and its bad-input handling."""

from __future__ import annotations

import imageio.v2 as imageio
import pytest
from conftest import run_cli


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    from tirl_phys.cli import main
    from tirl_phys.scenario import Scenario, parse_grid

    tmp = tmp_path_factory.mktemp("render")
    sc = Scenario(parse_grid([".....", ".#...", "....."]), [[0, 0], [2, 4]], [[0, 3], [2, 1]], 0.5, "cli")
    sc.save(tmp / "cli.json")
    out = tmp / "run"
    assert main(["simulate", str(tmp / "cli.json"), "--solver", "odrmstar", "--executor", "adg", "--out", str(out),
                 "--no-progress"]) == 0  # fmt: skip
    return out


@pytest.mark.parametrize("style", ["dots", "3d"])
def test_render_rewrites_the_video_of_a_saved_run(saved_run, tmp_path, capsys, style):
    video = tmp_path / f"{style}.mp4"
    code, stdout, _ = run_cli(capsys, "render", saved_run, "--out", video, "--video-size", "160x120", "--style", style)
    assert code == 0 and str(video) in stdout
    with imageio.get_reader(video) as reader:
        frames = [f for f in reader]
    assert len(frames) == int(stdout.split(": ")[1].split()[0]) and frames[0].shape == (120, 160, 3)


def test_render_refuses_what_is_not_a_run(tmp_path, capsys):
    code, _, err = run_cli(capsys, "render", tmp_path / "nope")
    assert code == 2 and "no such run folder" in err
    code, _, err = run_cli(capsys, "render", tmp_path)
    assert code == 2 and "trace.npz is missing" in err
