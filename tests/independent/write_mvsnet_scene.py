#!/usr/bin/env python3
"""An independent writer of an MVSNet-layout scene, using only the Python standard library.

It follows the conventions of ../../README.md (OpenCV cameras, X_cam = R X_world + t, pixel
(c, r) centred at (u, v) = (c, r), z-depth, PFM rows bottom-to-top, little endian) without
sharing any code with awmvs, so that `awmvs info` and the Rust readers are checked against a
second implementation. The scene is a tilted textured plane n.X = D seen by three cameras.

    python3 tests/independent/write_mvsnet_scene.py tests/data/independent_scene

The output is committed; tests never run Python.
"""
import math
import os
import struct
import sys
import zlib

W, H = 40, 32
PLANE_N = (0.1, -0.05, 1.0)  # not normalised: plane is n . X = PLANE_D
PLANE_D = 5.0


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]


def matmul(a, b):
    return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def matvec(a, v):
    return [sum(a[i][k] * v[k] for k in range(3)) for i in range(3)]


def transpose(a):
    return [[a[j][i] for j in range(3)] for i in range(3)]


# (K, R, camera centre C); t = -R C.
VIEWS = [
    ([[60.0, 0.0, 19.5], [0.0, 60.0, 15.5], [0.0, 0.0, 1.0]], matmul(rot_y(0.0), rot_x(0.0)), [0.0, 0.0, 0.0]),
    ([[55.0, 0.0, 20.0], [0.0, 57.0, 16.0], [0.0, 0.0, 1.0]], rot_y(-0.08), [0.4, 0.0, 0.02]),
    ([[65.0, 0.0, 18.0], [0.0, 64.0, 15.0], [0.0, 0.0, 1.0]], matmul(rot_y(0.06), rot_x(0.05)), [-0.3, 0.25, -0.1]),
]


def texture(x, y):
    """Colour of the plane at world (x, y): smooth so bilinear look-ups are consistent."""
    r = 0.5 + 0.5 * math.sin(3.0 * x + 1.0)
    g = 0.5 + 0.5 * math.sin(2.5 * y - 0.5)
    b = 0.5 + 0.5 * math.sin(2.0 * (x + y))
    return tuple(int(round(255 * v)) for v in (r, g, b))


def inv3(m):
    a, b, c = m[0]
    d, e, f = m[1]
    g, h, i = m[2]
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    adj = [
        [e * i - f * h, c * h - b * i, b * f - c * e],
        [f * g - d * i, a * i - c * g, c * d - a * f],
        [d * h - e * g, b * g - a * h, a * e - b * d],
    ]
    return [[adj[r][s] / det for s in range(3)] for r in range(3)]


def render(k, r, c):
    """Per-pixel z-depth and colour of the plane seen by camera (K, R, C)."""
    k_inv = inv3(k)
    rt = transpose(r)
    depth = [[0.0] * W for _ in range(H)]
    rgb = [[(0, 0, 0)] * W for _ in range(H)]
    for row in range(H):
        for col in range(W):
            ray_cam = matvec(k_inv, [float(col), float(row), 1.0])  # z component is 1
            ray_w = matvec(rt, ray_cam)
            # C + s * ray_w on the plane: n.(C + s ray) = D; s is the z-depth since ray_cam.z = 1.
            s = (PLANE_D - sum(n * ci for n, ci in zip(PLANE_N, c))) / sum(n * ri for n, ri in zip(PLANE_N, ray_w))
            x = [ci + s * ri for ci, ri in zip(c, ray_w)]
            depth[row][col] = s
            rgb[row][col] = texture(x[0], x[1])
    return depth, rgb


def png(path, rgb):
    raw = b"".join(b"\x00" + bytes(v for px in row for v in px) for row in rgb)

    def chunk(tag, data):
        body = tag + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", W, H, 8, 2, 0, 0, 0)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def pfm(path, depth):
    with open(path, "wb") as f:
        f.write(b"Pf\n%d %d\n-1.0\n" % (W, H))
        for row in reversed(depth):  # bottom row first
            f.write(struct.pack("<%df" % W, *row))


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "independent_scene"
    for sub in ("images", "cams", "depths"):
        os.makedirs(os.path.join(out, sub), exist_ok=True)
    for i, (k, r, c) in enumerate(VIEWS):
        t = [-v for v in matvec(r, c)]
        depth, rgb = render(k, r, c)
        png(os.path.join(out, "images", "%08d.png" % i), rgb)
        pfm(os.path.join(out, "depths", "%08d.pfm" % i), depth)
        flat = [d for row in depth for d in row]
        dmin, dmax = 0.95 * min(flat), 1.05 * max(flat)
        num = 64
        with open(os.path.join(out, "cams", "%08d_cam.txt" % i), "w") as f:
            f.write("extrinsic\n")
            for row in range(3):
                f.write("%.10f %.10f %.10f %.10f\n" % (r[row][0], r[row][1], r[row][2], t[row]))
            f.write("0.0 0.0 0.0 1.0\n\nintrinsic\n")
            for row in k:
                f.write("%.6f %.6f %.6f\n" % tuple(row))
            f.write("\n%.6f %.6f %d %.6f\n" % (dmin, (dmax - dmin) / (num - 1), num, dmax))
    with open(os.path.join(out, "pair.txt"), "w") as f:
        f.write("%d\n" % len(VIEWS))
        for i in range(len(VIEWS)):
            others = [j for j in range(len(VIEWS)) if j != i]
            f.write("%d\n%d %s\n" % (i, len(others), " ".join("%d %.3f" % (j, 10.0 - j) for j in others)))


if __name__ == "__main__":
    main()
