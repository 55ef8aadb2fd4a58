"""A custom model and motion written in Python (no TOML file), solved.

A 5-mass biped without arms bows its trunk forward and back while standing on one leg,
holding the other foot off the ground. It does not walk (V = 0), so its momentum band is
given in kg m^2/s (band_absolute).

    python examples/custom_model.py [OUT_DIR]
"""
import sys

import snapopt
from snapopt.model import model_from_dict
from snapopt.motion import motion_from_dict

out = sys.argv[1] if len(sys.argv) > 1 else "example-custom"

model = model_from_dict({
    "name": "bowing_biped",
    "H": 1.0,
    "swing_ankle": "shank_sw",
    "foot": {"heel": 0.05, "toe": 0.10},
    "links": [
        {"name": "shank_st", "parent": "ground", "joint": "ankle", "length": 0.25, "limits": [-40, 40]},
        {"name": "thigh_st", "parent": "shank_st", "joint": "knee", "length": 0.25, "limits": [-120, 0]},
        {"name": "trunk", "parent": "thigh_st", "joint": "hip", "length": 0.40, "limits": [-30, 110]},
        {"name": "thigh_sw", "parent": "trunk", "attach": "proximal", "joint": "hip_sw",
         "length": 0.25, "offset": 180, "limits": [-100, 45]},
        {"name": "shank_sw", "parent": "thigh_sw", "joint": "knee_sw", "length": 0.25, "limits": [0, 130]},
    ],
    "masses": [
        {"name": "shank_st", "link": "shank_st", "at": 0.5, "mass": 2.0},
        {"name": "thigh_st", "link": "thigh_st", "at": 0.5, "mass": 4.0},
        {"name": "trunk", "link": "trunk", "at": 0.6, "mass": 16.0},
        {"name": "thigh_sw", "link": "thigh_sw", "at": 0.5, "mass": 4.0},
        {"name": "shank_sw", "link": "shank_sw", "at": 0.5, "mass": 2.0},
    ],
}, source="custom_model.py:model")

upright = {"ankle": 2, "knee": -5, "hip": 3, "hip_sw": -30, "knee_sw": 60}
bowed = {"ankle": -6, "knee": -10, "hip": 60, "hip_sw": -55, "knee_sw": 60}
motion = motion_from_dict({
    "name": "bow",
    "duration": 0.8,
    "sample_time": 0.01,
    "V": 0.0,
    "band_absolute": 2.0,           # |h_C,y| <= 2 kg m^2/s
    "interpolation": "pchip",
    "snapshots": [{"t": 0.0, "angles": upright}, {"t": 0.4, "angles": bowed},
                  {"t": 0.8, "angles": upright}],
}, source="custom_model.py:motion")

problem = snapopt.Problem(model, motion)
initial = snapopt.solve(problem, solver="iterative", max_iter=0)
print("reference:", initial.summary())
solution = snapopt.solve(problem, solver="iterative")
print("adapted:  ", solution.summary())
solution.save(out)
snapopt.plot.report(solution, out)
sys.exit(0 if solution.feasible else 3)
