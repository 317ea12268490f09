#!/usr/bin/env python3
"""Fusion threshold sweep for docs/fusion.md: fuse a copy of PRED with each config (`BIN fuse DIR
--config T`: the awmvs binary, or the awmvs-fusion example fuse_folder), score the cloud against
SCENE/gt_points.ply with `awmvs eval points`, append a row per config to OUT.csv.
usage: fusion_sweep.py BIN PRED SCENE OUT.csv [--label L] [--configs NAME=TOML ...]
Without --configs: the grid rel_depth_per_level x reproj_px_per_level x min_level.
Thresholds of eval points are in units of the scene's 48-plane interval (as awmvs demo)."""
import sys, os, re, json, subprocess, shutil, itertools, glob, argparse
ap = argparse.ArgumentParser()
ap.add_argument("bin"); ap.add_argument("pred"); ap.add_argument("scene"); ap.add_argument("csv")
ap.add_argument("--grid", default="full"); ap.add_argument("--label", default="")
ap.add_argument("--configs", nargs="*", default=None, help="explicit name=toml-file pairs")
ap.add_argument("--eval-bin", default="/work/wt-fusion-bin/awmvs")
a = ap.parse_args()

def depth_line(p):
    return [float(x) for x in open(p).read().split("\n")[11].split()]
sc = sorted(glob.glob(os.path.join(a.scene, "cams", "*_cam.txt")))
unit = sum((l[-1] - l[0]) / 47.0 for l in map(depth_line, sc)) / len(sc)
pc = sorted(glob.glob(os.path.join(a.pred, "cams", "*_cam.txt")))
pl = [depth_line(p) for p in pc]
interval = sum(l[1] for l in pl) / len(pl)
mid = sum((l[0] + l[3]) / 2 for l in pl) / len(pl)
planes = int(pl[0][2])

work = a.csv + ".work"
if os.path.exists(work): shutil.rmtree(work)
shutil.copytree(a.pred, work, ignore=shutil.ignore_patterns("previews", "masks", "points.ply"))

configs = []
if a.configs:
    for c in a.configs:
        name, f = c.split("=", 1)
        configs.append((name, open(f).read()))
else:
    rels = [1/1300, 0.002, 0.004, 0.007, 0.01, 0.015, 0.02, 0.03, 0.05]
    pxs = [0.25, 0.5, 0.75, 1.0, 1.5]
    lvls = [2, 3]
    for rel, px, ml in itertools.product(rels, pxs, lvls):
        configs.append((f"rel{rel:.5f}_px{px}_min{ml}",
                        f"rel_depth_per_level = {rel!r}\nreproj_px_per_level = {px!r}\nmin_level = {ml}\n"))
new = not os.path.exists(a.csv)
out = open(a.csv, "a")
if new:
    out.write("label,config,planes,width,interval,mid_depth,unit,min_level,reproj_px_per_level,rel_depth_per_level,"
              "kept,points,accuracy,completeness,overall,fscore1,fscore2,fscore5,acc_units,comp_units\n")
for name, text in configs:
    t = os.path.join(work, "t.toml")
    open(t, "w").write("write_masks = false\n" + text)
    r = subprocess.run([a.bin, "fuse", work, "--config", t], capture_output=True, text=True)
    if r.returncode != 0:
        print(name, "fuse failed", r.stderr[-500:]); continue
    m = re.search(r"^\s+total\s+(\d+)\s+\S+\s+\S+\s+([\d.]+)%\s+(\d+)", r.stdout + r.stderr, re.M)
    kept, pts = float(m.group(2)) / 100, int(m.group(3))
    eff = open(os.path.join(work, "fusion.toml")).read()
    get = lambda k: re.search(rf"^{k} = (.*)$", eff, re.M).group(1)
    j = os.path.join(work, "e.json")
    r = subprocess.run([a.eval_bin, "eval", "points", os.path.join(work, "points.ply"),
                        os.path.join(a.scene, "gt_points.ply"), "--tau", f"{unit},{2*unit},{5*unit}",
                        "--max-dist", str(20 * unit), "--downsample", str(0.25 * unit), "--json", j,
                        "--histogram", os.path.join(work, "h.png"), "-q"], capture_output=True, text=True)
    e = json.load(open(j))
    fk = sorted(k for k in e if k.startswith("fscore@"))
    fk.sort(key=lambda k: float(k.split("@")[1]))
    row = [a.label, name, planes, 0, interval, mid, unit, get("min_level"), get("reproj_px_per_level"),
           get("rel_depth_per_level"), kept, pts, e["accuracy"], e["completeness"], e["overall"],
           e[fk[0]], e[fk[1]], e[fk[2]], e["accuracy"] / unit, e["completeness"] / unit]
    out.write(",".join(str(x) for x in row) + "\n"); out.flush()
    print(f"{name:32s} kept {kept:.3f} acc {e['accuracy']/unit:.3f}u comp {e['completeness']/unit:.3f}u F1 {e[fk[0]]:.3f}")
