"""A wiring smoke run of paper-hardware-ankle on an UNCONVERGED knee-ankle gait: NOT a result.

    python -m tools.knee_ankle_smoke ITERATIONS CONTROLLER MAX_SIM_TIME_S

Solves the knee-ankle gait problem for ITERATIONS SNOPT iterations (a non-gait), writes it
and its ankle PD to /tmp/ankle18_try/, and runs the scenario's settings on it for one step
or MAX_SIM_TIME_S: it checks that the pieces run together (docs/knee_ankle.md), nothing else.
"""
import sys
import time
from pathlib import Path

import numpy as np

from drake_prosthesis.gait.gait_file import load_gait, save_gait
from drake_prosthesis.gait_design.ankle_gait import (
    ANKLE_PD_GAINS,
    AnkleGaitProblem,
    ankle_pd_from_solution,
)
from drake_prosthesis.gait_design.mocap import load_human_gait
from drake_prosthesis.gait_design.optimization import GaitOptions
from drake_prosthesis.sim.scenarios import load_scenario
from drake_prosthesis.sim.simulation import simulate

out = Path("/tmp/ankle18_try")
out.mkdir(exist_ok=True)
P = AnkleGaitProblem(load_human_gait(), GaitOptions(max_iterations=int(sys.argv[1])),
                     seed=load_gait())
sol = P.solve()
print("gait", sol.status, sol.solve_time_s)
save_gait(sol.gait, out / "smoke.yaml")
pd = ankle_pd_from_solution(sol, *ANKLE_PD_GAINS)
# A non-gait's set points may pass the schedule's +-45 deg: clipped for the smoke run.
for s in (pd.ps, pd.pns):
    s.set_points_deg = [float(np.clip(x, -44, 44)) for x in s.set_points_deg]
config = load_scenario("paper-hardware", controller=sys.argv[2], steps=1)
config.name = "paper-hardware-ankle-smoke"
config.model_config = "full"
config.gait_file = str(out / "smoke.yaml")
config.plant.foot = "flat"
config.prosthesis.foot = "flat"
config.prosthesis.ankle = "pd"
config.prosthesis.ankle_pd = pd
config.prosthesis.hardware.base_pitch_from = "flat-foot"
config.max_sim_time_s = float(sys.argv[3])
t0 = time.process_time()
r = simulate(config)
s = r.summary
print({k: s.get(k) for k in ("steps_completed", "fell", "fall_message", "stop_reason",
                              "sim_time_s", "rms_stance_knee_deg", "qp_solves", "qp_failures")})
print("cpu", time.process_time() - t0)
