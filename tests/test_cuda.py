"""The GPU backend (``--device cuda``): the same numbers as the CPU kernels, and a clean fallback."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from markerless.body import load_preset
from markerless.cameras import default_rig
from markerless.errors import InputError
from markerless.likelihood import DeviceWarning, gpu_available, make_likelihood
from markerless.track import TrackConfig

HERE = Path(__file__).parent


def test_gpu_kernels_equal_cpu_kernels_on_the_cuda_simulator():
    pytest.importorskip("numba.cuda", reason="this numba has no CUDA target (install markerless[cuda])")
    env = {**os.environ, "NUMBA_ENABLE_CUDASIM": "1"}
    done = subprocess.run([sys.executable, str(HERE / "cuda_cases.py")], env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    diff = json.loads(done.stdout.strip().splitlines()[-1])
    assert set(diff) == {"edge-region", "silhouette", "joints"}
    assert max(diff.values()) < 1e-9, diff


@pytest.mark.skipif(not gpu_available(), reason="no CUDA GPU")
def test_gpu_kernels_equal_cpu_kernels_on_the_gpu():
    import cuda_cases

    diff = cuda_cases.largest_differences(n_states=2000)
    assert max(diff.values()) < 1e-9, diff


@pytest.mark.skipif(gpu_available(), reason="a GPU is present")
def test_cuda_without_a_gpu_warns_and_runs_on_the_cpu():
    with pytest.warns(DeviceWarning, match="no CUDA GPU"):
        lik = make_likelihood("silhouette", load_preset("default"), default_rig(1), device="cuda")
    assert lik.backend == "numba"


def test_cpu_device_does_not_touch_cuda():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert make_likelihood("edge-region", load_preset("default"), default_rig(1)).backend == "numba"


def test_device_setting_is_validated():
    assert TrackConfig(device="cuda").device == "cuda"
    with pytest.raises(InputError, match="device") as err:
        TrackConfig(device="gpu")
    assert err.value.field == "device"
