#!/usr/bin/env python3
"""Second implementation of `awmvs eval points` (numpy + scipy cKDTree), and its test data.

Two modes:

  python tests/eval_agreement.py write-data
      Regenerates tests/data/eval/: small MAT v5 files written by scipy.io.savemat (plain and
      compressed) with the values they hold (mat_expected.json), and the golden clouds
      (golden_gt.ply, golden_pred.ply, golden_obsmask.mat, golden_plane.mat) with the metrics
      this script computes on them (golden.json). The Rust tests read these; they never need
      Python.

  python tests/eval_agreement.py agree --awmvs target/release/awmvs [--points 1000000]
      Builds larger deterministic clouds (a wavy DTU-like surface in mm, a ground plane, a
      partial noisy prediction with outliers), runs `awmvs eval points` on them (once with the
      mask, plane and thinning, saving the thinned cloud so both sides score the same points;
      once without), recomputes every metric here, and prints the relative differences.
      Exits non-zero when one exceeds --tolerance (default 0.5%).

The reference follows DTUeval-python (jzhangbs/DTUeval-python eval.py, mvs-notes section 4.2):
inbound box BB_min - patch <= p < BB_max + 2 patch, voxel = around((p - BB_min)/Res) with BB as
float32, accuracy over the in-mask points against all GT, completeness from the GT above the
plane against the inbound prediction, means over distances < max_dist; plus Tanks-and-Temples
precision/recall (strict <) and F = 2PR/(P+R).

Run with /work/venv-torch/bin/python (numpy, scipy).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import scipy.io
from scipy.spatial import cKDTree

HERE = os.path.dirname(os.path.abspath(__file__))
DATA = os.path.join(HERE, "data", "eval")


# ----------------------------------------------------------------------------- PLY


def write_ply(path, pts):
    pts = np.ascontiguousarray(pts, dtype="<f4")
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(pts)}\n"
        "property float x\nproperty float y\nproperty float z\nend_header\n"
    )
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(pts.tobytes())


PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def read_ply(path):
    """x, y, z of a binary little-endian PLY whose first element is the vertex list."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    lines = data[:end].decode("ascii").splitlines()
    assert "format binary_little_endian 1.0" in lines, f"{path}: expected binary LE"
    n, props, in_vertex = 0, [], False
    for line in lines:
        tok = line.split()
        if tok[:1] == ["element"]:
            in_vertex = tok[1] == "vertex"
            if in_vertex:
                n = int(tok[2])
        elif tok[:1] == ["property"] and in_vertex:
            props.append((tok[2], "<" + PLY_TYPES[tok[1]]))
    arr = np.frombuffer(data, dtype=np.dtype(props), count=n, offset=end)
    return np.stack([arr["x"], arr["y"], arr["z"]], -1).astype(np.float64)


# ----------------------------------------------------------------------------- reference


def reference_metrics(pred, gt, max_dist, taus, mask=None, plane=None, patch=60.0):
    """DTUeval-python's numbers on already-thinned `pred` (float64 arrays, N x 3)."""
    pred = pred[np.isfinite(pred).all(-1)]
    gt = gt[np.isfinite(gt).all(-1)]
    if mask is not None:
        obs, bb, res = mask
        bb = bb.astype(np.float32).astype(np.float64)
        inbound = ((pred >= bb[:1] - patch) & (pred < bb[1:] + patch * 2)).sum(-1) == 3
        data_in = pred[inbound]
        grid = np.around((data_in - bb[:1]) / res).astype(np.int64)
        gin = ((grid >= 0) & (grid < np.array(obs.shape)[None])).sum(-1) == 3
        g = grid[gin]
        in_obs = obs[g[:, 0], g[:, 1], g[:, 2]].astype(bool)
        data_in_obs = data_in[gin][in_obs]
    else:
        data_in = data_in_obs = pred
    if plane is not None:
        hom = np.concatenate([gt, np.ones_like(gt[:, :1])], -1)
        stl_above = gt[(plane.reshape((1, 4)) * hom).sum(-1) > 0]
    else:
        stl_above = gt
    d2s = cKDTree(gt).query(data_in_obs, k=1)[0] if len(data_in_obs) else np.zeros(0)
    if len(data_in):
        s2d = cKDTree(data_in).query(stl_above, k=1)[0]
    else:
        s2d = np.full(len(stl_above), np.inf)
    out = {
        "accuracy": float(d2s[d2s < max_dist].mean()),
        "completeness": float(s2d[s2d < max_dist].mean()),
        "accuracy_median": float(np.median(d2s[d2s < max_dist])),
        "completeness_median": float(np.median(s2d[s2d < max_dist])),
    }
    out["overall"] = 0.5 * (out["accuracy"] + out["completeness"])
    for t in taus:
        p = float((d2s < t).mean()) if len(d2s) else 0.0
        r = float((s2d < t).mean())
        key = fmt_tau(t)
        out[f"precision@{key}"] = p
        out[f"recall@{key}"] = r
        out[f"fscore@{key}"] = 2 * p * r / (p + r) if p + r > 0 else 0.0
    out["counts"] = {
        "pred_inbound": int(len(data_in)),
        "pred_in_mask": int(len(data_in_obs)),
        "gt_above_plane": int(len(stl_above)),
    }
    return out


def fmt_tau(t):
    """Rust's shortest f64 formatting for the values we use: 5.0 -> '5', 0.5 -> '0.5'."""
    return str(int(t)) if float(t).is_integer() else repr(float(t))


# ----------------------------------------------------------------------------- scenes


def surface_z(x, y, amp, sx, sy):
    return amp * np.sin(x / sx) * np.cos(y / sy)


def make_scene(rng, n_gt, n_ground, n_pred, size, amp, sx, sy, res, noise, n_out):
    """GT on z = f(x, y) over [0, size]^2 plus a ground plane at z = -3 amp (removed by the plane);
    a partial prediction (x < 0.85 size) with Gaussian noise, outliers above the object (in the
    inbound box, outside the mask), and far points (outside the inbound box)."""
    x, y = rng.uniform(0, size, n_gt), rng.uniform(0, size, n_gt)
    gt_obj = np.stack([x, y, surface_z(x, y, amp, sx, sy)], -1)
    gx, gy = rng.uniform(0, size, n_ground), rng.uniform(0, size, n_ground)
    ground = np.stack([gx, gy, np.full(n_ground, -3.0 * amp)], -1)
    gt = np.concatenate([gt_obj, ground])
    px, py = rng.uniform(0, 0.85 * size, n_pred), rng.uniform(0, size, n_pred)
    pz = surface_z(px, py, amp, sx, sy) + rng.normal(0, noise, n_pred)
    pred = np.stack([px, py, pz], -1)
    ox, oy = rng.uniform(0, size, n_out), rng.uniform(0, size, n_out)
    outl = np.stack([ox, oy, rng.uniform(2 * amp, 6 * amp, n_out)], -1)
    far = rng.uniform(-1, 1, (n_out, 3)) * 10 * size + np.array([0, 0, 50 * size])
    pred = np.concatenate([pred, outl, far])
    # Quantise to f32 here: both implementations then read the very same coordinates.
    gt = gt.astype(np.float32).astype(np.float64)
    pred = pred.astype(np.float32).astype(np.float64)
    # Mask: voxels whose centre lies within 2 voxels of the surface, and y < 0.9 size.
    bb = np.array([[-2 * res, -2 * res, -4 * amp], [size + 2 * res, size + 2 * res, 2 * amp]])
    dims = np.floor((bb[1] - bb[0]) / res).astype(int) + 1
    ix, iy, iz = np.meshgrid(*[np.arange(d) for d in dims], indexing="ij")
    cx, cy, cz = bb[0, 0] + res * ix, bb[0, 1] + res * iy, bb[0, 2] + res * iz
    obs = (np.abs(cz - surface_z(cx, cy, amp, sx, sy)) < 2 * res) & (cy < 0.9 * size)
    plane = np.array([[0.0], [0.0], [1.0], [2.0 * amp]])  # z > -2 amp
    return gt, pred, (obs, bb, float(res)), plane


def save_mask(path, mask, compress=True):
    obs, bb, res = mask
    scipy.io.savemat(path, {"ObsMask": obs, "BB": bb, "Res": np.array([[res]])},
                     do_compression=compress)


# ----------------------------------------------------------------------------- write-data


def write_data():
    os.makedirs(DATA, exist_ok=True)
    # MAT reader fixtures: every storage type we read, plus classes we must skip.
    b = np.zeros((2, 3, 4), dtype=bool)
    for i in range(2):
        for j in range(3):
            for k in range(4):
                b[i, j, k] = (i + 2 * j + 3 * k) % 3 == 0
    mats = {
        "d": np.array([[1.5, -2.0, 3.25], [4.0, 5.5, -6.75]]),
        "single": np.array([[0.5], [2.0]], dtype=np.float32),
        "i16": np.array([[-3, 7, 32000]], dtype=np.int16),
        "u32": np.array([[4000000000]], dtype=np.uint32),
        "u8": np.arange(6, dtype=np.uint8).reshape(2, 3),
        "i8": np.array([[-128, 0, 127]], dtype=np.int8),
        "i64": np.array([[-(2**40), 5]], dtype=np.int64),
        "mask3": b,
        "scalar": 7.25,
        "empty": np.zeros((0, 3)),
        "txt": "hello",
        "cell": np.array([1.0, "a"], dtype=object),
        "st": {"a": 1.0},
        "a_long_variable_name": np.array([[1.0, 2.0]]),
    }
    expected = {}
    for name, v in mats.items():
        if name in ("txt", "cell", "st"):
            expected[name] = {"unsupported": True}
            continue
        a = np.atleast_2d(np.asarray(v))
        expected[name] = {
            "dims": list(a.shape),
            "values": [float(x) for x in a.flatten(order="F")],
            "logical": bool(a.dtype == bool),
        }
    for compress, fname in ((False, "mat_types.mat"), (True, "mat_types_z.mat")):
        scipy.io.savemat(os.path.join(DATA, fname), mats, do_compression=compress)
    with open(os.path.join(DATA, "mat_expected.json"), "w") as f:
        json.dump(expected, f, indent=1)

    # Golden clouds: small enough to commit (about 25 KB), scored here with cKDTree.
    rng = np.random.default_rng(20240601)
    gt, pred, mask, plane = make_scene(rng, n_gt=1000, n_ground=200, n_pred=700, size=60.0,
                                       amp=5.0, sx=10.0, sy=8.0, res=5.0, noise=0.5, n_out=25)
    write_ply(os.path.join(DATA, "golden_gt.ply"), gt)
    write_ply(os.path.join(DATA, "golden_pred.ply"), pred)
    save_mask(os.path.join(DATA, "golden_obsmask.mat"), mask, compress=True)
    save_mask(os.path.join(DATA, "golden_obsmask_plain.mat"), mask, compress=False)
    scipy.io.savemat(os.path.join(DATA, "golden_plane.mat"), {"P": plane})
    taus = [0.5, 1.0, 2.0]
    golden = {
        "config": {"max_dist": 20.0, "tau": taus, "inbound_margin": 60.0, "downsample": 0.0},
        "masked": reference_metrics(gt=gt, pred=pred, max_dist=20.0, taus=taus,
                                    mask=mask, plane=plane.ravel()),
        "unmasked": reference_metrics(gt=gt, pred=pred, max_dist=20.0, taus=taus),
        "mask_dims": list(mask[0].shape),
        "mask_observed": int(mask[0].sum()),
    }
    with open(os.path.join(DATA, "golden.json"), "w") as f:
        json.dump(golden, f, indent=1)
    print(f"wrote {DATA}")


# ----------------------------------------------------------------------------- agree


KEYS = ["accuracy", "completeness", "overall", "accuracy_median", "completeness_median"]


def compare(ours, ref, taus, tol):
    worst = 0.0
    keys = KEYS + [f"{m}@{fmt_tau(t)}" for t in taus for m in ("precision", "recall", "fscore")]
    for k in keys:
        a, b = ours[k], ref[k]
        rel = abs(a - b) / max(abs(b), 1e-12)
        worst = max(worst, rel)
        flag = "" if rel <= tol else "   <-- over tolerance"
        print(f"  {k:22s} awmvs {a:.8f}  scipy {b:.8f}  rel diff {rel:.2e}{flag}")
    for k, v in ref["counts"].items():
        print(f"  count {k:16s} awmvs {ours['counts'][k]}  scipy {v}")
        if ours["counts"][k] != v:
            worst = max(worst, 1.0)
    return worst


def agree(args):
    rng = np.random.default_rng(args.seed)
    n = args.points
    gt, pred, mask, plane = make_scene(rng, n_gt=n, n_ground=n // 4, n_pred=n, size=300.0,
                                       amp=30.0, sx=40.0, sy=30.0, res=4.0, noise=0.3,
                                       n_out=n // 50)
    taus = [0.5, 1.0, 2.0]
    worst = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        paths = {k: os.path.join(tmp, k) for k in
                 ("gt.ply", "pred.ply", "mask.mat", "plane.mat", "down.ply", "a.json", "b.json")}
        write_ply(paths["gt.ply"], gt)
        write_ply(paths["pred.ply"], pred)
        save_mask(paths["mask.mat"], mask)
        scipy.io.savemat(paths["plane.mat"], {"P": plane})
        tau_arg = ",".join(fmt_tau(t) for t in taus)
        runs = [
            ("mask + plane + thinning at 0.5", paths["a.json"],
             ["--mask", paths["mask.mat"], "--plane", paths["plane.mat"], "--downsample", "0.5",
              "--save-downsampled", paths["down.ply"]], True),
            ("no mask, no plane, no thinning", paths["b.json"], ["--downsample", "0"], False),
        ]
        for label, js, extra, masked in runs:
            cmd = [args.awmvs, "eval", "points", paths["pred.ply"], paths["gt.ply"],
                   "--tau", tau_arg, "--max-dist", "20", "--seed", "3", "--json", js] + extra
            t0 = time.time()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            t_ours = time.time() - t0
            with open(js) as f:
                ours = json.load(f)
            used = read_ply(paths["down.ply"]) if masked else pred
            t0 = time.time()
            ref = reference_metrics(pred=used, gt=gt, max_dist=20.0, taus=taus,
                                    mask=mask if masked else None,
                                    plane=plane.ravel() if masked else None)
            t_ref = time.time() - t0
            print(f"{label}: {len(pred)} predicted, {len(used)} scored before the mask, "
                  f"{len(gt)} GT points; awmvs {t_ours:.2f} s (whole command), "
                  f"scipy {t_ref:.2f} s (metrics only)")
            worst = max(worst, compare(ours, ref, taus, args.tolerance))
    print(f"largest relative difference: {worst:.2e} (tolerance {args.tolerance:.1e})")
    return 0 if worst <= args.tolerance else 1


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    sub = ap.add_subparsers(dest="mode", required=True)
    sub.add_parser("write-data")
    a = sub.add_parser("agree")
    a.add_argument("--awmvs", default=os.path.join(HERE, "..", "target", "release", "awmvs"))
    a.add_argument("--points", type=int, default=400_000)
    a.add_argument("--seed", type=int, default=1)
    a.add_argument("--tolerance", type=float, default=0.005)
    args = ap.parse_args()
    if args.mode == "write-data":
        write_data()
        return 0
    return agree(args)


if __name__ == "__main__":
    sys.exit(main())
