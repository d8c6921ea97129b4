#!/usr/bin/python3
"""vedet-eval through the built binary: exit codes (1 bad file, 2 bad usage), one-line
messages naming the file, and the OUT.json structure of docs/evaluation.md."""
import json
import os
import subprocess
import sys

tool, work = sys.argv[1], sys.argv[2]
os.makedirs(work, exist_ok=True)
failures = []

BOX = {"label": "car", "center": [10.0, 0.0, -1.0], "size": [2.0, 4.0, 1.5], "yaw": 0.1,
       "velocity": [1.0, 0.0]}


def write(name, content):
    path = os.path.join(work, name)
    with open(path, "w") as f:
        f.write(content if isinstance(content, str) else json.dumps(content))
    return path


def frames(*dets, fid="a", score=None):
    out = []
    for d in dets:
        d = dict(d)
        if score is not None:
            d["score"] = score
        out.append(d)
    return {"frames": [{"id": fid, "detections": out}]}


def run(args, want_rc, needle=None):
    p = subprocess.run([tool] + args, capture_output=True, text=True)
    label = " ".join(args)
    if p.returncode != want_rc:
        failures.append(f"{label}: exit {p.returncode}, want {want_rc}; stderr {p.stderr!r}")
        return p
    if want_rc == 1:
        lines = p.stderr.splitlines()
        if len(lines) != 1:
            failures.append(f"{label}: want one line on stderr, got {p.stderr!r}")
        elif needle and needle not in lines[0]:
            failures.append(f"{label}: {needle!r} not in {lines[0]!r}")
        if "Traceback" in p.stderr or "terminate" in p.stderr:
            failures.append(f"{label}: crash text {p.stderr!r}")
    return p


gt = write("gt.json", frames(BOX))
pred = write("pred.json", frames(BOX, score=0.9))
missing = os.path.join(work, "missing.json")
bad_json = write("bad.json", '{"frames": [')
unknown = write("unknown.json", frames(dict(BOX, label="cat"), score=0.9))
no_score = write("no_score.json", frames(BOX))
no_center = write("no_center.json", frames({k: v for k, v in BOX.items() if k != "center"}, score=0.9))
other_id = write("other_id.json", frames(BOX, fid="zz", score=0.9))
not_object = write("not_object.json", "[1, 2]")

# Bad usage: exit 2.
run([], 2)
run(["--pred", pred], 2)
run(["--pred", pred, "--gt", gt, "--bogus", "x"], 2)
run(["--pred", pred, "--gt"], 2)

# Bad files: exit 1, one line naming the file and the problem.
run(["--pred", missing, "--gt", gt], 1, missing + ": cannot open")
run(["--pred", pred, "--gt", missing], 1, missing + ": cannot open")
run(["--pred", pred, "--gt", bad_json], 1, bad_json + ": not valid JSON")
run(["--pred", not_object, "--gt", gt], 1, not_object + ": expected a JSON object")
run(["--pred", unknown, "--gt", gt], 1, unknown + ": frames[0].detections[0]: unknown label 'cat'")
run(["--pred", no_score, "--gt", gt], 1, no_score + ": missing key 'score'")
run(["--pred", no_center, "--gt", gt], 1, no_center + ": missing key 'center'")
run(["--pred", other_id, "--gt", gt], 1, other_id + ": frame id 'zz' is not in the ground truth")
run(["--pred", pred, "--gt", gt, "--json", "/nonexistent/dir/out.json"], 1,
    "/nonexistent/dir/out.json: cannot create file")

# A good run: table on stdout, OUT.json with exactly the keys of docs/evaluation.md.
out = os.path.join(work, "out.json")
p = run(["--pred", pred, "--gt", gt, "--json", out], 0)
if p.returncode == 0:
    if "NDS" not in p.stdout or "car" not in p.stdout:
        failures.append(f"table missing from stdout: {p.stdout!r}")
    with open(out) as f:
        r = json.load(f)
    top = {"mAP", "NDS", "mATE", "mASE", "mAOE", "mAVE", "per_class"}
    if set(r) != top:
        failures.append(f"top-level keys {sorted(r)}")
    classes = {"car", "truck", "bus", "trailer", "construction_vehicle", "pedestrian",
               "motorcycle", "bicycle", "traffic_cone", "barrier"}
    if set(r.get("per_class", {})) != classes:
        failures.append(f"per_class keys {sorted(r.get('per_class', {}))}")
    keys = {"AP", "AP@0.5", "AP@1.0", "AP@2.0", "AP@4.0", "ATE", "ASE", "AOE", "AVE"}
    for c, v in r.get("per_class", {}).items():
        if set(v) != keys:
            failures.append(f"{c}: keys {sorted(v)}")
    car = r["per_class"]["car"]
    if abs(car["AP"] - 1.0) > 1e-12 or abs(r["mAP"] - 0.1) > 1e-12:
        failures.append(f"car AP {car['AP']}, mAP {r['mAP']}")
    if r["per_class"]["truck"]["ATE"] is not None:
        failures.append("truck (no GT) ATE should be null")

# --frame: one ground-truth frame; PRED may then be a frames file or one frame's detections
# as vedet-run --out writes them. The second GT frame has a car 3 m away from the first's, so
# evaluating everything (pred only in frame a) and evaluating frame a alone differ.
BOX_B = dict(BOX, center=[13.0, 0.0, -1.0])
gt2 = write("gt2.json", {"frames": [{"id": "a", "detections": [BOX]},
                                    {"id": "b", "detections": [BOX_B]}]})
single = write("single.json", {"precision": "int8", "detections": [dict(BOX, score=0.9, query=3)]})
single_bad = write("single_bad.json", {"detections": [dict(BOX, label="cat", score=0.9)]})
run(["--pred", single, "--gt", gt2], 1, single + ": holds one frame's detections")
run(["--pred", single, "--gt", gt2, "--frame", "zz"], 1, gt2 + ": has no frame with id 'zz'")
run(["--pred", other_id, "--gt", gt2, "--frame", "a"], 1, other_id + ": has no frame with id 'a'")
run(["--pred", single_bad, "--gt", gt2, "--frame", "a"], 1,
    single_bad + ": detections[0]: unknown label 'cat'")
run(["--pred", single, "--gt", gt2, "--frame", ""], 2)
maps = {}
for name, args in [("all", ["--pred", pred, "--gt", gt2]),
                   ("frame_a_single", ["--pred", single, "--gt", gt2, "--frame", "a"]),
                   ("frame_a_frames", ["--pred", pred, "--gt", gt2, "--frame", "a"]),
                   ("frame_b_single", ["--pred", single, "--gt", gt2, "--frame", "b"])]:
    o = os.path.join(work, f"frame_{name}.json")
    if run(args + ["--json", o], 0).returncode == 0:
        with open(o) as f:
            maps[name] = json.load(f)["per_class"]["car"]["AP"]
# Hand-computed: all frames: one TP of two GT cars, precision 1 up to recall 0.5 and none
# above. The devkit's calc_ap keeps the 101-point precision curve from index
# round(100 * min_recall) + 1 = 11 (recall 0.11 .. 1.0, 90 points), subtracts min_precision 0.1,
# clips at 0 and divides the mean by 0.9: 40 points of 0.9 -> 40 / 90.
rec = [i / 100 for i in range(101)]
prec = [1.0 if r <= 0.5 + 1e-12 else 0.0 for r in rec]
kept = [max(p - 0.1, 0.0) for p in prec[11:]]
ap_half = sum(kept) / len(kept) / 0.9
# frame b alone with frame a's prediction placed in b: 3 m off -> matches at 4 m only.
want = {"all": ap_half, "frame_a_single": 1.0, "frame_a_frames": 1.0, "frame_b_single": 0.25}
for k, v in want.items():
    if k not in maps or abs(maps[k] - v) > 1e-9:
        failures.append(f"--frame case {k}: car AP {maps.get(k)}, want {v}")

if failures:
    print("\n".join(failures))
    sys.exit(1)
print("ok")
