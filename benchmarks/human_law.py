"""The human's continuous feedback-linearizing law, one evaluation, three ways, paired.

``python -m benchmarks.human_law [--passes N]``: thread CPU of ``HumanController.torque``
on 20 random states of each domain (the interface at rest), N passes, the three laws
interleaved on each state: ``kkt+np`` (eq. 1-2's KKT system assembled in Python and
``np.linalg.solve``: the law before issue 15's third pass), ``kkt+gesv`` (the same KKT, the
solves by ``common.linalg.solve``) and ``chain+gesv`` (``dynamics="drake"``: the
stance-pinned chain's affine response, the default). Prints the medians and the paired
ratios against ``chain+gesv``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import drake_prosthesis.control.human_controller as human_controller
import drake_prosthesis.plant.dynamics as dynamics
from drake_prosthesis.common.linalg import solve as gesv
from drake_prosthesis.gait.gait_file import load_gait
from drake_prosthesis.models.generation import model_path
from drake_prosthesis.models.params import ModelParams
from drake_prosthesis.plant.hybrid_plant import PNS, PS, HumanProsthesisPlant
from drake_prosthesis.plant.planar_model import PlanarModel


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--passes", type=int, default=15)
    args = parser.parse_args()
    urdf = model_path(ModelParams(), "human_prosthesis", "sim")
    plant = HumanProsthesisPlant(PlanarModel(urdf))
    gait, config = load_gait(), human_controller.HumanControlConfig(rate_hz=0.0)

    def law(kind: str) -> human_controller.HumanController:
        return human_controller.HumanController(PlanarModel(urdf), plant.constraints_per_domain(),
                                                gait, config, kind)

    laws = {"kkt+np": (law("reference"), np.linalg.solve), "kkt+gesv": (law("reference"), gesv),
            "chain+gesv": (law("drake"), gesv)}
    rng = np.random.default_rng(0)
    model = plant.model
    interface = [model.q_index(j) for j in ("socket_x", "socket_z", "socket_pitch")]
    states = []
    for domain in (PS, PNS):
        for _ in range(20):
            q, v = rng.normal(scale=0.4, size=model.nq), rng.normal(size=model.nv)
            q[interface] = v[interface] = 0.0
            states.append((q, v, rng.normal(scale=30, size=1), domain))
    times: dict[str, list[int]] = {k: [] for k in laws}
    for k in range(args.passes):
        for q, v, u_s, domain in states:
            q = q + 1e-9 * k                      # a new state each pass: no memo hit
            for name, (h, solve) in laws.items():
                human_controller.solve = dynamics.solve = solve
                t0 = time.thread_time_ns()
                h.torque(q, v, u_s, domain)
                times[name].append(time.thread_time_ns() - t0)
    human_controller.solve = dynamics.solve = gesv
    for name, t in times.items():
        print(f"{name:11s} median {np.median(t) / 1e3:7.1f} µs CPU per evaluation")
    base = np.array(times["chain+gesv"])
    for name in ("kkt+np", "kkt+gesv"):
        print(f"paired ratio {name} / chain+gesv: {np.median(np.array(times[name]) / base):.3f}")


if __name__ == "__main__":
    main()
