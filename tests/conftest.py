"""Shared fixtures: the generated models, loaded once per test session."""

from __future__ import annotations

import os

import numpy as np
import pytest

from drake_prosthesis.models.generation import model_path
from drake_prosthesis.models.params import ModelParams
from drake_prosthesis.plant.planar_model import PlanarModel


def in_ci() -> bool:
    """Under CI (``CI=true``, as ``.ci/run`` runs): a test that needs a system tool
    (Chromium, Graphviz) must run there, never skip."""
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def load(model: str, config: str) -> PlanarModel:
    return PlanarModel(model_path(ModelParams(), model, config))


@pytest.fixture(scope="session")
def full_sim() -> PlanarModel:
    return load("human_prosthesis", "sim")


@pytest.fixture(scope="session")
def full() -> PlanarModel:
    return load("human_prosthesis", "full")


@pytest.fixture(scope="session")
def sub_sim() -> PlanarModel:
    return load("prosthesis", "sim")


@pytest.fixture(scope="session")
def sub_full() -> PlanarModel:
    return load("prosthesis", "full")


def random_state(model: PlanarModel, seed: int, interface_rigid: bool = True):
    """A random (q, q̇) with the interface at rest (q_f = 0, q̇_f = 0)."""
    rng = np.random.default_rng(seed)
    q = rng.normal(scale=0.4, size=model.nq)
    v = rng.normal(scale=1.0, size=model.nv)
    if interface_rigid:
        for j in ("socket_x", "socket_z", "socket_pitch"):
            q[model.q_index(j)] = 0.0
            v[model.v_index(j)] = 0.0
    return q, v


def care_by_hand(q1: float, q2: float) -> np.ndarray:
    """P of the CARE Fᵀ P + P F − P G Gᵀ P + Q = 0 for one output ÿ = ν (RES-CLF, paper
    §III-A), Q = diag(q1, q2), entrywise: p12² = q1, p11 = p12 p22, p22² = 2 p12 + q2."""
    p12 = np.sqrt(q1)
    p22 = np.sqrt(q2 + 2 * p12)
    return np.array([[p12 * p22, p12], [p12, p22]])
