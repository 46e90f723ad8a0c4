import os

import pytest

from tirl_phys.cli import main
from tirl_phys.scenario import Scenario, parse_grid

# Keep test processes from oversubscribing the 2 CI cores.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")


def run_cli(capsys, *argv):
    """Run ``tirl-phys ARGV`` in-process: (exit code, stdout, stderr).  Arguments may be paths or numbers."""
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


@pytest.fixture()
def scenario_file(tmp_path):
    """A small JSON scenario with an obstacle and two robots crossing, for the physics CLI tests."""
    sc = Scenario(parse_grid([".....", ".#...", "....."]), [[0, 0], [2, 4]], [[0, 3], [2, 1]], 0.5, "cli")
    path = tmp_path / "cli.json"
    sc.save(path)
    return path


def tiny_config(**changes):
    """The committed ``tiny`` training config with short schedules (a few updates per test) and ``changes``."""
    from tirl_phys.train import load_config

    base = dict(updates=400, checkpoint_every=400, val_every=400, log_every=5, learning_starts=10)
    return load_config("tiny").replace(**(base | changes))


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """ODrM* demos of the ``tiny`` config (24 small instances; a few seconds), shared by a test module."""
    from tirl_phys.train import dataset as ds
    from tirl_phys.train import load_config

    root = tmp_path_factory.mktemp("demos")
    ds.generate_demos(load_config("tiny"), root, progress=False)
    return root
