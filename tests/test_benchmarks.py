import shutil

import numpy as np
import pytest

from tirl_phys import InputError
from tirl_phys.benchmarks import AGENTS, SIZES, data_dir, load_dhc, load_dhc_arrays


def test_all_settings_load_and_match_facts():
    for size in SIZES:
        for n in AGENTS:
            a = load_dhc_arrays(size, n)
            assert a["maps"].shape == (200, size, size) and a["starts"].shape == (200, n, 2)
    cases = load_dhc(40, 16)
    assert len(cases) == 200 and cases[0].num_agents == 16


def test_checksum_mismatch_is_refused(tmp_path):
    src = data_dir() / "DHC_40x40_4agents.npz"
    with np.load(src) as d:
        arrays = {k: d[k].copy() for k in d.files}
    arrays["goals"][0, 0, 0] ^= 1
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    with pytest.raises(InputError, match="checksum mismatch"):
        load_dhc(40, 4, path=bad)
    shutil.copy(src, tmp_path / "ok.npz")
    assert len(load_dhc(40, 4, path=tmp_path / "ok.npz")) == 200


def test_unknown_setting():
    with pytest.raises(InputError, match="no DHC setting"):
        load_dhc(50, 4)
