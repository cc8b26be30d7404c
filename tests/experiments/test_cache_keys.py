"""Cache entries verify the key they were written under (issue 28): another frame's entry is never served."""

from __future__ import annotations

import shutil
import warnings

import numpy as np
import pytest

from shmp.experiments.cache import ArrayStore


def test_an_entry_under_another_keys_name_is_not_served(tmp_path):
    store = ArrayStore(tmp_path)
    store.save("features", "aa11", {"X": np.arange(3.0)}, {"frame": "mug_01_00000001"})
    store.save("features", "bb22", {"X": np.arange(5.0)}, {"frame": "knife_02_00000001"})
    assert store.has("features", "aa11") and store.has("features", "bb22")
    arrays, meta = store.load("features", "aa11")
    assert meta == {"frame": "mug_01_00000001"} and arrays["X"].tolist() == [0.0, 1.0, 2.0]
    # another frame's entry in this frame's place: not served, so the bank recomputes it
    shutil.copy(store.path("features", "bb22"), store.path("features", "aa11"))
    with pytest.warns(UserWarning, match=r"aa11\.npz: cache entry records the key bb22\.\.\., not its own aa11"):
        assert not store.has("features", "aa11")
    with pytest.warns(UserWarning, match="not used, recomputed"):
        assert store.load("features", "aa11") is None
    store.save("features", "aa11", {"X": np.arange(3.0)}, {"frame": "mug_01_00000001"})  # the recomputed entry
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert store.has("features", "aa11") and store.load("features", "aa11")[1]["frame"] == "mug_01_00000001"


def test_an_entry_that_records_no_key_is_recomputed(tmp_path):
    store = ArrayStore(tmp_path)
    p = store.path("encoders", "cc33")
    p.parent.mkdir(parents=True)
    np.savez_compressed(p, x=np.arange(2), __meta__=np.frombuffer(b'{"m": 1}', np.uint8))  # an older shmp's entry
    assert not store.has("encoders", "cc33") and store.load("encoders", "cc33") is None
