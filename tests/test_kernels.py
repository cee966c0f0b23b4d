"""The CPU kernels are pinned (safedoa.base.kernels): chapter 6's quick network trains to the same
bits whichever kernels the environment asks for, and the pin is what makes it so."""
import os
import subprocess
import sys

import numpy as np
import pytest

from safedoa.base import kernels
from safedoa.enclosures.network import load_model

# what another machine's CPU would pick, as far as this one can run it: torch's scalar kernels,
# MKL's own branch, numpy's baseline loops (every dispatch target off: on an AVX-512 CPU,
# X86_V3 off leaves X86_V4 and AVX512_ICL on), OpenBLAS's older kernels
ELSEWHERE = {"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "AUTO",
             "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR", "OPENBLAS_CORETYPE": "Nehalem"}


def train_in_a_new_process(tmp_path, environ: dict):
    """`safedoa train van_der_pol` (quick, seed 0, one thread), in a new interpreter with
    `environ` added to its environment."""
    out = tmp_path / "w.npz"
    env = {k: v for k, v in os.environ.items() if k not in kernels.PINNED} | environ
    subprocess.run([sys.executable, "-m", "safedoa", "train", "van_der_pol", "--out", out, "--threads", "1"],
                   env=env, check=True, capture_output=True, timeout=900)
    return load_model(out, 2)


def same_bits(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip((*a.weights, *a.biases), (*b.weights, *b.biases), strict=True))


@pytest.mark.xdist_group("kernels-pinned")
def test_the_network_is_the_same_bits_whichever_kernels_the_environment_asks_for(vdp_model, tmp_path):
    """Chapter 6's quick network (vdp_model: as the book's build trained it) and the same
    training asked, in a new process, for the kernels of another machine."""
    mlp, _ = vdp_model
    assert mlp.metadata["kernels"] | {"late": []} == {
        "pinned": True, "torch": "AVX2", "mkl_cbwr": "COMPATIBLE", "numpy": "X86_V3", "openblas": "Haswell",
        "late": []}
    other = train_in_a_new_process(tmp_path, ELSEWHERE)
    assert other.metadata["kernels"]["torch"] == "AVX2" and other.metadata["kernels"]["numpy"] == "X86_V3"
    assert same_bits(mlp, other)


@pytest.mark.xdist_group("kernels-native")
def test_without_the_pin_other_kernels_train_another_network(vdp_model, tmp_path):
    """The control: the kernels matter, so the test above could fail."""
    mlp, _ = vdp_model
    other = train_in_a_new_process(tmp_path, ELSEWHERE | {kernels.OPT_OUT: "native"})
    recorded = other.metadata["kernels"]
    assert recorded["pinned"] is False and recorded["torch"] == "DEFAULT" and recorded["mkl_cbwr"] == "AUTO"
    assert recorded["numpy"] == "baseline"
    assert not same_bits(mlp, other)


def test_pin_sets_every_variable_and_native_sets_none():
    env = {}
    assert kernels.pin(env) == kernels.PINNED and env == kernels.PINNED
    env = {kernels.OPT_OUT: " Native "}
    assert kernels.pin(env) == {} and env == {kernels.OPT_OUT: " Native "}
    assert os.environ["ATEN_CPU_CAPABILITY"] == "avx2"  # this process: conftest imports safedoa first
