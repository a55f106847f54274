"""Check a `kneesim osim --simulated` export with OpenSim itself (run by tests/opensim.rs).

python check.py EXPORT_DIR SIMULATION_DIR

Loads EXPORT_DIR/model.osim (initSystem), and at every row of EXPORT_DIR/kinematics.mot
measures against the kneesim run in SIMULATION_DIR:
- each ligament's length against ligaments.csv (mm), overall and per ligament;
- the tibial anatomical frame (the joint's child frame) against frames.csv, as the pose of
  the tibia relative to the femur (kneesim's femur is hinged, OpenSim's welded to ground);
- the generalised forces that hold the pose (inverse dynamics at zero speed and
  acceleration) of the five coordinates other than the flexion, which kneesim commands.
Prints one JSON object with the largest of each; the Rust test holds them to tolerances.
"""
import csv
import json
import math
import os
import sys

import numpy as np
import opensim as osim

# OpenSim opens opensim.log in the directory it loads a model from; not in the export.
osim.Logger.removeFileSink()

export, simulation = sys.argv[1], sys.argv[2]
model = osim.Model(os.path.join(export, "model.osim"))
state = model.initSystem()

motion = osim.TimeSeriesTable(os.path.join(export, "kinematics.mot"))
labels = list(motion.getColumnLabels())
in_degrees = motion.getTableMetaDataAsString("inDegrees") == "yes"
coordinates = model.getCoordinateSet()


def rows(name):
    with open(os.path.join(simulation, name), newline="") as f:
        return list(csv.DictReader(f))


lengths_mm = {(int(r["step"]), r["ligament"]): float(r["length_mm"]) for r in rows("ligaments.csv")}
frames = {int(r["step"]): r for r in rows("frames.csv")}
contact_n = {}
for r in rows("contact.csv"):
    contact_n[int(r["step"])] = contact_n.get(int(r["step"]), 0.0) + float(r["force_n"])


def frame_of(row, bone):
    origin = np.array([float(row[f"{bone}_origin_{c}"]) for c in "xyz"])
    axes = np.array([[float(row[f"{bone}_{a}_{c}"]) for c in "xyz"] for a in "xyz"]).T
    return origin, axes


def transform_in_ground(frame):
    t = frame.getTransformInGround(state)
    r = np.array([[t.R().get(i, j) for j in range(3)] for i in range(3)])
    p = np.array([t.p().get(i) for i in range(3)])
    return p, r


ligaments = [f for f in (osim.Blankevoort1991Ligament.safeDownCast(model.getForceSet().get(i))
                         for i in range(model.getForceSet().getSize())) if f is not None]
joint = model.getJointSet().get("knee")
femur_jcs, tibia_jcs = joint.getParentFrame(), joint.getChildFrame()
free = [c for c in labels if c != "knee_flexion"]
solver = osim.InverseDynamicsSolver(model)

worst = {"length_mm": 0.0, "origin_mm": 0.0, "axis": 0.0, "moment_nm": 0.0, "force_n": 0.0,
         "steps": [], "per_ligament_mm": {}}
rows_checked = 0
for i in range(motion.getNumRows()):
    step = int(round(motion.getIndependentColumn()[i]))
    values = motion.getRowAtIndex(i)
    for j, name in enumerate(labels):
        c = coordinates.get(name)
        v = values[j]
        if in_degrees and c.getMotionType() == osim.Coordinate.Rotational:
            v = math.radians(v)
        c.setValue(state, v, False)
        c.setSpeedValue(state, 0.0)
    model.realizeAcceleration(state)

    for lig in ligaments:
        key = (step, lig.getName())
        if key in lengths_mm:
            gap = abs(lig.getLength(state) * 1e3 - lengths_mm[key])
            worst["length_mm"] = max(worst["length_mm"], gap)
            per = worst["per_ligament_mm"]
            per[lig.getName()] = max(per.get(lig.getName(), 0.0), gap)

    # Expected tibial frame in OpenSim's ground: F0 · F_k⁻¹ · T_k.
    fo, fr = frame_of(frames[step], "femur")
    to, tr = frame_of(frames[step], "tibia")
    rel_p, rel_r = fr.T @ (to - fo), fr.T @ tr
    p0, r0 = transform_in_ground(femur_jcs)
    expected_p, expected_r = p0 * 1e3 + r0 @ rel_p, r0 @ rel_r
    p, r = transform_in_ground(tibia_jcs)
    worst["origin_mm"] = max(worst["origin_mm"], float(np.abs(p * 1e3 - expected_p).max()))
    worst["axis"] = max(worst["axis"], float(np.abs(r - expected_r).max()))

    tau = solver.solve(state, osim.Vector(state.getNU(), 0.0))
    step_force_n, step_moment_nm = 0.0, 0.0
    for name in free:
        c = coordinates.get(name)
        # The knee's coordinates are the model's only mobilities, in the joint's order.
        index = [coordinates.get(k).getName() for k in range(coordinates.getSize())].index(name)
        g = abs(tau.get(index))
        if c.getMotionType() == osim.Coordinate.Rotational:
            step_moment_nm = max(step_moment_nm, g)
        else:
            step_force_n = max(step_force_n, g)
    worst["moment_nm"] = max(worst["moment_nm"], step_moment_nm)
    worst["force_n"] = max(worst["force_n"], step_force_n)
    # Per step: the largest generalised force and moment, and kneesim's total contact force.
    worst["steps"].append([step, step_force_n, step_moment_nm, contact_n.get(step, 0.0)])
    rows_checked += 1

worst["rows"] = rows_checked
worst["ligaments"] = len(ligaments)
worst["opensim"] = osim.GetVersion()
print(json.dumps(worst))
