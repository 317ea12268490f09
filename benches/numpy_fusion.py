#!/usr/bin/env python3
"""Plain numpy implementation of awmvs-fusion's per-view filtering + fusion, for timing against
the Rust one on the same inputs (written by `cargo run -p awmvs-fusion --release --example
fusion_bench`), and for checking that both keep the same pixels.

    python3 benches/numpy_fusion.py DIR [DIR ...] [--repeat N] [--json OUT.json]

Each DIR is one size written by the Rust example (`depth/`, `confidence/`, `cams/`, `ppm/`,
`pair.txt`, `rust.json`, `rust_final.u8`). The algorithm is the one of awmvs-fusion with the
default config, step for step (D²HC-RMVSNet's dynamic check, mvs-notes §2.7):

* photometric mask: confidence >= 0.25;
* round trip per source: back-project the reference pixel at its depth, move into the source
  camera (point must be in front), project, sample the source depth bilinearly — the four
  neighbours must all be inside the image and have a depth, else the source disagrees —,
  back-project, move into the reference camera (in front), project;
* level i = 2..10 agrees when reprojection error < i/4 px and relative depth error < i/1300;
  kept if at some level i at least i sources agree;
* fused depth = (d_ref + sum of reprojected depths agreeing at level 10) / (count_10 + 1);
  back-project, colour from the reference image.

Only numpy (float64 geometry, vectorised over the pixels with a depth, one source at a time).
The timed part excludes file reading, like the Rust timing. Prints a table with the Rust
timings from rust.json and the ratio numpy / Rust, and the agreement of the final masks.
"""

import argparse
import json
import os
import sys
import time

import numpy as np

CONF_THRESHOLD = 0.25
LEVELS = np.arange(2, 11)
PX_PER_LEVEL = 0.25
REL_PER_LEVEL = 1.0 / 1300.0
MAX_SOURCES = 10


def read_pfm(path):
    with open(path, "rb") as f:
        magic = f.readline().strip()
        if magic != b"Pf":
            raise ValueError(f"{path}: expected a grey PFM, found {magic!r}")
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        dtype = "<f4" if scale < 0 else ">f4"
        data = np.frombuffer(f.read(w * h * 4), dtype=dtype).reshape(h, w)
    return np.ascontiguousarray(data[::-1]).astype(np.float32)  # PFM rows run bottom-up


def read_ppm(path):
    with open(path, "rb") as f:
        assert f.readline().strip() == b"P6"
        w, h = map(int, f.readline().split())
        assert int(f.readline()) == 255
        return np.frombuffer(f.read(w * h * 3), dtype=np.uint8).reshape(h, w, 3)


def read_cam(path):
    lines = open(path).read().split("\n")
    ext = np.array([[float(v) for v in lines[i].split()] for i in range(1, 5)])
    k = np.array([[float(v) for v in lines[i].split()] for i in range(7, 10)])
    return k, ext[:3, :3].copy(), ext[:3, 3].copy()


def read_pair(path):
    tok = open(path).read().split()
    n = int(tok[0])
    pos, pairs = 1, {}
    for _ in range(n):
        ref = int(tok[pos])
        m = int(tok[pos + 1])
        pairs[ref] = [int(tok[pos + 2 + 2 * j]) for j in range(m)]
        pos += 2 + 2 * m
    return pairs


# The geometry is written out component by component, in the same order of operations as the
# Rust code (glam 0.30 matrix products, inverse and dot products; no fused multiply-add), so the
# two implementations compute bit-identical numbers and keep exactly the same pixels.


def matvec(m, x, y, z):
    """m @ (x, y, z), as glam's DMat3 * DVec3."""
    return (
        m[0, 0] * x + m[0, 1] * y + m[0, 2] * z,
        m[1, 0] * x + m[1, 1] * y + m[1, 2] * z,
        m[2, 0] * x + m[2, 1] * y + m[2, 2] * z,
    )


def matmul(a, b):
    """a @ b, as glam's DMat3 * DMat3 (entry (i, j) = a[i,0] b[0,j] + a[i,1] b[1,j] + a[i,2] b[2,j])."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]
    return out


def cross(a, b):
    return np.array([a[1] * b[2] - b[1] * a[2], a[2] * b[0] - b[2] * a[0], a[0] * b[1] - b[0] * a[1]])


def inverse(m):
    """glam's DMat3::inverse (adjugate over the determinant); columns are glam's axes."""
    x, y, z = m[:, 0], m[:, 1], m[:, 2]
    t0, t1, t2 = cross(y, z), cross(z, x), cross(x, y)
    det = z[0] * t2[0] + z[1] * t2[1] + z[2] * t2[2]
    inv_det = 1.0 / det
    return np.stack([t0 * inv_det, t1 * inv_det, t2 * inv_det], axis=1).T


def relative_pose(a, b):
    """Pose of camera b relative to a (Camera::relative_pose_to): X_b = R X_a + t."""
    r = matmul(b["R"], a["R"].T)
    rt = matvec(r, *a["t"])
    return r, np.array([b["t"][0] - rt[0], b["t"][1] - rt[1], b["t"][2] - rt[2]])


def sample_bilinear(depth, u, v):
    """Bilinear sample at (u, v) (pixel centres at integers), NaN unless all four neighbours are
    inside the image and have a depth (as DepthMap::sample_bilinear)."""
    h, w = depth.shape
    ok = (u >= 0) & (v >= 0)  # also rejects NaN
    uu = np.where(ok, u, 0.0)
    vv = np.where(ok, v, 0.0)
    c0f = np.floor(uu)
    r0f = np.floor(vv)
    ok &= (c0f < w) & (r0f < h)
    fu = uu - c0f
    fv = vv - r0f
    c0 = np.where(ok, c0f, 0).astype(np.int64)
    r0 = np.where(ok, r0f, 0).astype(np.int64)
    c1 = c0 + (fu > 0)
    r1 = r0 + (fv > 0)
    ok &= (c1 < w) & (r1 < h)
    c1 = np.where(ok, c1, 0)
    r1 = np.where(ok, r1, 0)
    d00 = depth[r0, c0].astype(np.float64)
    d10 = depth[r0, c1].astype(np.float64)
    d01 = depth[r1, c0].astype(np.float64)
    d11 = depth[r1, c1].astype(np.float64)
    for d in (d00, d10, d01, d11):
        ok &= (d > 0) & (d < np.inf)
    val = (1 - fu) * (1 - fv) * d00 + fu * (1 - fv) * d10 + (1 - fu) * fv * d01 + fu * fv * d11
    return np.where(ok, val, np.nan)


def fuse_view(ref, srcs):
    """ref/srcs: dicts with K, R, t, depth (and conf, image for ref). Returns (final mask,
    points [N,3] float32, colours [N,3], num_views [N])."""
    depth = ref["depth"]
    h, w = depth.shape
    valid = (depth > 0) & (depth < np.inf)
    rows, cols = np.nonzero(valid)
    x = cols.astype(np.float64)
    y = rows.astype(np.float64)
    d = depth[rows, cols].astype(np.float64)
    k_inv = inverse(ref["K"])
    rx, ry, rz = matvec(k_inv, x, y, 1.0)
    sc = d / rz
    xr0, yr0, zr0 = rx * sc, ry * sc, rz * sc
    nl = len(LEVELS)
    px2 = (LEVELS * PX_PER_LEVEL) ** 2
    rel = LEVELS * REL_PER_LEVEL
    counts = np.zeros((nl, len(d)), dtype=np.int32)
    depth_sum = np.zeros(len(d))
    for src in srcs:
        # The round trip folded into two affine maps (PairGeometry::new).
        r_rs, t_rs = relative_pose(ref, src)
        r_sr, t_sr = relative_pose(src, ref)
        ks, kr = src["K"], ref["K"]
        ks_inv = inverse(ks)
        r_sr_kinv = matmul(r_sr, ks_inv)
        fwd, fwd_t = matmul(ks, r_rs), matvec(ks, *t_rs)
        back, back_t = matmul(kr, r_sr_kinv), matvec(kr, *t_sr)
        fz, bz, iz = r_rs[2], r_sr_kinv[2], ks_inv[2]
        unit_ray_z = iz[0] == 0 and iz[1] == 0 and iz[2] == 1
        with np.errstate(divide="ignore", invalid="ignore"):
            zs = fz[0] * xr0 + fz[1] * yr0 + fz[2] * zr0 + t_rs[2]
            hx, hy, hz = matvec(fwd, xr0, yr0, zr0)
            hx, hy, hz = hx + fwd_t[0], hy + fwd_t[1], hz + fwd_t[2]
            inv = 1.0 / hz
            front = zs > 0
            u = np.where(front, hx * inv, np.nan)
            v = np.where(front, hy * inv, np.nan)
            ds = sample_bilinear(src["depth"], u, v)
            s = ds if unit_ray_z else ds / (iz[0] * u + iz[1] * v + iz[2] * 1.0)
            zr = s * (bz[0] * u + bz[1] * v + bz[2] * 1.0) + t_sr[2]
            gx, gy, gz = matvec(back, u, v, 1.0)
            gx, gy, gz = gx * s + back_t[0], gy * s + back_t[1], gz * s + back_t[2]
            inv_r = 1.0 / gz
            dx = gx * inv_r - x
            dy = gy * inv_r - y
            dist2 = dx * dx + dy * dy
            err = np.abs(zr - d)
            fails = np.zeros(len(d), dtype=np.int32)
            for k in range(nl):
                fails += ~((dist2 < px2[k]) & (err < rel[k] * d))
            agrees = (fails < nl) & (zr > 0)
        # A source agreeing from level `fails` on agrees at every looser level.
        for k in range(nl):
            counts[k] += agrees & (fails <= k)
        depth_sum += np.where(agrees, zr, 0.0)
    geo = np.any(counts >= LEVELS[:, None], axis=0)
    photo = ref["conf"][rows, cols] >= CONF_THRESHOLD
    keep = geo & photo
    n = counts[-1][keep]
    fused = (depth_sum[keep] + d[keep]) / (n + 1.0)
    # Camera::back_project: X_cam = ray · (d / ray_z), world = Rᵀ (X_cam − t).
    f = fused / rz[keep]
    cx = rx[keep] * f - ref["t"][0]
    cy = ry[keep] * f - ref["t"][1]
    cz = rz[keep] * f - ref["t"][2]
    wx, wy, wz = matvec(ref["R"].T, cx, cy, cz)
    points = np.stack([wx, wy, wz], axis=1).astype(np.float32)
    colours = ref["image"][rows[keep], cols[keep]]
    final = np.zeros((h, w), dtype=np.uint8)
    final[rows[keep], cols[keep]] = 1
    return final, points, colours, (n + 1).astype(np.float32)


def load(dir_, view, with_ref_data):
    k, r, t = read_cam(os.path.join(dir_, "cams", f"{view:08d}_cam.txt"))
    out = {"K": k, "R": r, "t": t, "depth": read_pfm(os.path.join(dir_, "depth", f"{view:08d}.pfm"))}
    if with_ref_data:
        out["conf"] = read_pfm(os.path.join(dir_, "confidence", f"{view:08d}.pfm"))
        out["image"] = read_ppm(os.path.join(dir_, "ppm", f"{view:08d}.ppm"))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dirs", nargs="+")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", help="write the results here")
    args = ap.parse_args()
    rows = []
    for dir_ in args.dirs:
        rust = json.load(open(os.path.join(dir_, "rust.json")))
        ref_id = rust["reference"]
        pairs = read_pair(os.path.join(dir_, "pair.txt"))
        ref = load(dir_, ref_id, True)
        srcs = [load(dir_, s, False) for s in pairs[ref_id][:MAX_SOURCES]]
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            final, points, colours, num_views = fuse_view(ref, srcs)
            times.append((time.perf_counter() - t0) * 1e3)
        ms = float(np.median(times))
        h, w = final.shape
        rust_final = np.fromfile(os.path.join(dir_, "rust_final.u8"), dtype=np.uint8).reshape(h, w)
        differ = int(np.count_nonzero(rust_final != final))
        rust_points = np.fromfile(os.path.join(dir_, "rust_points.f32"), dtype=np.float32).reshape(-1, 3)
        same_points = rust_points.shape == points.shape and bool(np.array_equal(rust_points, points))
        rows.append(
            {
                "size": f"{w}x{h}",
                "sources": len(srcs),
                "numpy_ms": ms,
                "rust_ms_1_thread": rust["ms_1_thread"],
                "rust_ms_n_threads": rust["ms_n_threads"],
                "threads": rust["threads"],
                "numpy_points": int(len(points)),
                "rust_points": rust["points"],
                "mask_pixels_differing": differ,
                "points_bit_identical": same_points,
            }
        )
    print(f"numpy {np.__version__}, Python {sys.version.split()[0]}, median of {args.repeat}")
    print(
        f"{'size':>10} {'sources':>8} {'numpy ms':>10} {'Rust 1t ms':>11} {'ratio':>7} "
        f"{'Rust Nt ms':>11} {'ratio':>7} {'points np/rs':>20} {'mask diff px':>13} {'same xyz':>9}"
    )
    for r in rows:
        print(
            f"{r['size']:>10} {r['sources']:>8} {r['numpy_ms']:>10.1f} {r['rust_ms_1_thread']:>11.1f} "
            f"{r['numpy_ms'] / r['rust_ms_1_thread']:>6.1f}x {r['rust_ms_n_threads']:>11.1f} "
            f"{r['numpy_ms'] / r['rust_ms_n_threads']:>6.1f}x "
            f"{str(r['numpy_points']) + '/' + str(r['rust_points']):>20} {r['mask_pixels_differing']:>13} "
            f"{str(r['points_bit_identical']):>9}"
        )
    print(f"(ratio = numpy time / Rust time; Nt = {rows[0]['threads']} rayon threads)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
