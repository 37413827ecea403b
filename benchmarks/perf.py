"""Issue 15's benchmarks: the plant's derivative by path, a high-rate run, parallel compare."""

from __future__ import annotations

import time

import numpy as np

from drake_prosthesis.models.generation import model_path
from drake_prosthesis.models.model_error import true_plant_params
from drake_prosthesis.models.params import load_model_params
from drake_prosthesis.plant.hybrid_plant import DYNAMICS, HumanProsthesisPlant, PlantConfig
from drake_prosthesis.plant.planar_model import PlanarModel
from drake_prosthesis.sim.scenarios import load_scenario
from drake_prosthesis.sim.simulation import simulate


def walk_states(steps: int = 1, max_states: int = 200) -> tuple[str, list[tuple]]:
    """(the plant's URDF, evenly thinned (q, v, domain) of an id-clf-qp-ff walk)."""
    config = load_scenario("paper-sim", controller="id-clf-qp-ff", steps=steps)
    config.max_sim_time_s = 10.0
    params = true_plant_params(load_model_params(config.params_file or None), config.model_error)
    urdf = str(model_path(params, "human_prosthesis", config.model_config))
    logs = simulate(config).logs
    x, domain = logs["x"], np.round(logs["domain"][:, 0]).astype(int)
    keep = np.unique(np.linspace(0, len(x) - 1, min(max_states, len(x))).astype(int))
    nq = x.shape[1] // 2
    return urdf, [(x[k, :nq], x[k, nq:], int(domain[k])) for k in keep]


def derivative_times(states: list[tuple], urdf: str, repeats: int) -> dict[str, list[float]]:
    """Thread CPU µs of one ``CalcTimeDerivatives`` of the plant by each path, paired on
    each state (the two back to back), and max |Δq̈| between the paths."""
    rng = np.random.default_rng(0)
    setups, torques = {}, {}
    for d in DYNAMICS:
        plant = HumanProsthesisPlant(PlanarModel(urdf), PlantConfig(dynamics=d))
        ctx = plant.CreateDefaultContext()
        for port in ("u_r", "u_s"):     # the same torques for both paths
            n = plant.GetInputPort(port).size()
            torques.setdefault(port, rng.normal(scale=20, size=n))
            plant.GetInputPort(port).FixValue(ctx, torques[port])
        setups[d] = (plant, ctx, plant.AllocateTimeDerivatives())
    out: dict[str, list[float]] = {d: [] for d in DYNAMICS}
    out["ratio"], out["max_dvdot"] = [], []
    for _ in range(repeats):
        for q, v, domain in states:
            xdot = {}
            for d, (plant, ctx, der) in setups.items():
                plant.set_initial_state(ctx, q, v, domain)
                t0 = time.thread_time_ns()
                plant.CalcTimeDerivatives(ctx, der)
                out[d].append((time.thread_time_ns() - t0) / 1e3)
                xdot[d] = der.CopyToVector()
            out["ratio"].append(out["reference"][-1] / out["drake"][-1])
            out["max_dvdot"].append(float(np.abs(xdot["drake"] - xdot["reference"]).max()))
    return out


def high_rate_run(rate_hz: float, steps: int) -> dict:
    """paper-sim id-clf-qp-fest at ``rate_hz``: the summary with the whole call's wall and
    this process's CPU seconds."""
    config = load_scenario("paper-sim", controller="id-clf-qp-fest", steps=steps)
    config.prosthesis.rate_hz = rate_hz
    t0, c0 = time.perf_counter(), time.process_time()
    summary = simulate(config).summary
    summary["total_wall_s"] = time.perf_counter() - t0
    summary["total_cpu_s"] = time.process_time() - c0
    return summary


def compare_wall(steps: int, workers: int) -> float:
    """Wall seconds of every paper-sim variant (``compare``'s runs) on ``workers``."""
    from drake_prosthesis.experiments.compare import simulate_variants

    t0 = time.perf_counter()
    simulate_variants("paper-sim", steps, workers, progress=False)
    return time.perf_counter() - t0
