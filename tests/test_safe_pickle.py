"""evo.store.safe_pickle: pickled data files load; files that would run code are refused unrun."""

import os
import pickle
import subprocess

import numpy as np
import pytest

from evo.landscape import paper_files
from evo.landscape.paper_files import MalformedFileError
from evo.store import safe_pickle


class _RunsCommand:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


class _CallsSubprocess:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (subprocess.call, (["touch", str(self.marker)],))


@pytest.mark.parametrize("payload", [_RunsCommand, _CallsSubprocess])
@pytest.mark.parametrize("as_npy", [True, False])
def test_a_file_that_would_run_a_command_is_refused_and_the_command_does_not_run(tmp_path, payload, as_npy):
    marker = tmp_path / "ran"
    evil = {93: payload(marker)}
    path = tmp_path / ("raw_results.npy" if as_npy else "updated_results.pkl")
    if as_npy:
        np.save(path, evil, allow_pickle=True)
    else:
        with open(path, "wb") as f:
            pickle.dump(evil, f)
    with pytest.raises(safe_pickle.UnsafePickleError, match=r"refusing to load (posix\.system|subprocess\.call)"):
        safe_pickle.load(path)
    reader = paper_files.read_raw_results if as_npy else lambda p: paper_files.read_updated_results(p, np.array([93]))
    with pytest.raises(MalformedFileError, match="refusing to load.*not loaded"):
        reader(path)
    assert not marker.exists()


@pytest.mark.parametrize("protocol", [2, 3, 4, 5])
def test_the_papers_layouts_load(tmp_path, protocol):
    trajectories = {np.int64(93): np.linspace(-5, -4, 300), 118: list(np.linspace(-5, -3, 300))}
    with open(tmp_path / "raw.pkl", "wb") as f:
        pickle.dump(trajectories, f, protocol=protocol)
    loaded = safe_pickle.load(tmp_path / "raw.pkl")
    np.testing.assert_array_equal(loaded[93], trajectories[np.int64(93)])
    assert loaded[118] == trajectories[118]
    np.save(tmp_path / "raw_results.npy", trajectories, allow_pickle=True)
    ids, traj, best = paper_files.read_raw_results(tmp_path / "raw_results.npy")
    assert ids.tolist() == [93, 118] and traj.shape == (2, 300) and best[1] == -3.0
    updated = {93: np.float64(-3.5), 118: -2.0}
    with open(tmp_path / "updated_results.pkl", "wb") as f:
        pickle.dump(updated, f, protocol=protocol)
    assert paper_files.read_updated_results(tmp_path / "updated_results.pkl", ids).tolist() == [-3.5, -2.0]


def test_plain_npy_arrays_load_without_pickle(tmp_path):
    np.save(tmp_path / "ids.npy", np.arange(5))
    np.testing.assert_array_equal(safe_pickle.load(tmp_path / "ids.npy"), np.arange(5))
