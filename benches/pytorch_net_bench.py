"""PyTorch CPU baseline for the awmvs network (reference model of tests/golden/awmvs_ref.py).

    /work/venv-torch/bin/python benches/pytorch_net_bench.py --quick   # about a minute
    /work/venv-torch/bin/python benches/pytorch_net_bench.py           # full, skips > 10 min shapes

Shapes (B = 1; W x H):
  train:  forward + backward of one training sample (tape over D, loss = CE + Wasserstein-1 on
          the offset-corrected depths, as the default adaptive Wasserstein loss), 160x128,
          D in {48, 192}, V in {3, 7}
  infer:  streaming inference (no_grad, one pass over the slices with online softmax and the
          offset rings), 640x512 and 1600x1200, D in {128, 512}, V = 3 (--infer-views)

Every run happens in a subprocess of its own, so that its peak RSS (ru_maxrss) is its own.
Each (kind, V) is first probed after a warm-up run with two small D (train: D = 2, 6 at its own
160x128; infer: D = 2, 12 at 160x128 and 320x256), each D in a process of its own, the
faster of two runs; time and peak RSS above the
interpreter's baseline are fitted as `a + b·D` (streaming memory does not grow with D, so there
only the larger peak is kept) and, for inference, extrapolated linearly in the pixel count to the
real shape (conv cost and activation memory are linear in H·W). `--quick` reports only these
estimates (marked `est`, about a minute). The full mode then runs every shape whose estimate fits
the limits (10 min, --max-rss-gb) for real, up to 3 times (median), and lists the others as
skipped with their estimates. Timings use the threads torch sees (torch.get_num_threads()); the
machine may be shared, so the load average is printed.

`--json FILE` also writes the results keyed as `awmvs bench net --json` (e.g.
`train_160x128_d48_v3`), for `awmvs bench net --baseline FILE` (see benches/compare_net.sh):
ms, rss_mb (MiB), how ("run": measured, median of `reps`; "est": estimate, `note` says why).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests" / "golden"))

LIMIT_S = 600.0
THREADS = 0  # 0: torch's default (one per core)


def rig(v, h, w, torch):
    """A small forward-facing rig: reference at the origin, sources on a circle of radius 0.3."""
    import math

    f = 1.2 * w
    k = torch.tensor([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]], dtype=torch.float64)
    ks, rs, ts = [], [], []
    for i in range(v):
        a = 2 * math.pi * i / max(1, v - 1)
        c = torch.zeros(3, dtype=torch.float64) if i == 0 else torch.tensor([0.3 * math.cos(a), 0.3 * math.sin(a), 0.0], dtype=torch.float64)
        r = torch.eye(3, dtype=torch.float64)
        ks.append(k)
        rs.append(r)
        ts.append(-r @ c)
    return torch.stack(ks)[None], torch.stack(rs)[None], torch.stack(ts)[None]


def one(kind, h, w, v, ds, reps):
    """Runs one (kind, H, W, V) for each D in `ds`, `reps` times each; prints a JSON line with the
    times and the peak RSS after each D (ru_maxrss is monotonic: run the D values ascending)."""
    import torch
    import awmvs_ref as ref

    if THREADS:
        torch.set_num_threads(THREADS)
    torch.manual_seed(0)
    model = ref.AwmvsNet()
    cams = rig(v, h, w, torch)
    imgs = ref.standardise(torch.rand(1, v, 3, h, w) * 255)
    base_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    res = []
    for d in [2] + list(ds):  # the first, untimed run warms up (oneDNN primitives, allocator)
        depths = torch.linspace(2.0, 6.0, d)[None]
        times = []
        for _ in range(reps):
            t0 = time.perf_counter()
            if kind == "train":
                model.train()
                model.zero_grad(set_to_none=True)
                out = model.forward_train(imgs, cams, depths)
                gt = torch.full((1, h, w), 3.3)
                label = (depths.view(1, d, 1, 1) - gt[:, None]).abs().argmin(1)
                sp = ref.spacing(depths).view(1, d, 1, 1)
                interval = (depths[0, 1] - depths[0, 0]).abs()
                ce = torch.nn.functional.cross_entropy(out["logits"], label)
                err = (depths.view(1, d, 1, 1) + out["offset_units"] * sp - gt[:, None]).abs() / interval
                (ce + (out["prob"] * err).sum(1).mean()).backward()
                del out
            else:
                model.eval()
                with torch.no_grad():
                    out = model.infer_streaming(imgs, cams, depths)
                float(out["depth"].sum())
            times.append(time.perf_counter() - t0)
        res.append({"d": d, "times": times, "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024})
    print(json.dumps({"base_mb": base_mb, "runs": res[1:], "threads": torch.get_num_threads()}))


def run_child(kind, h, w, v, ds, reps, timeout):
    cmd = [sys.executable, __file__, "--threads", str(THREADS), "--one", kind, str(h), str(w), str(v),
           ",".join(map(str, ds)), str(reps)]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None
    if p.returncode != 0:
        raise RuntimeError(f"{cmd}: {p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


class Probe:
    """Time and peak RSS fitted as `a + b·D` from two small D at each probe size, then linearly in
    the pixel count P over the probe sizes (proportionally to P with one size)."""

    def __init__(self, kind, v, sizes, k1, k2):
        self.k1, self.k2 = k1, k2
        self.fits = []  # (P, t0, t_per, rss0, rss_per)
        for ph, pw in sizes:
            # One process per D, so that each peak RSS is that D's alone (after a D = 2 warm-up).
            ra = run_child(kind, ph, pw, v, [k1], 2, LIMIT_S)
            rb = run_child(kind, ph, pw, v, [k2], 2, LIMIT_S)
            (r1,), (r2,) = ra["runs"], rb["runs"]
            t1, t2 = min(r1["times"]), min(r2["times"])  # the min is the least disturbed by load
            t_per = max(0.0, (t2 - t1) / (k2 - k1))
            self.base = min(ra["base_mb"], rb["base_mb"])
            if kind == "train":  # the tape grows with D
                m_per = max(0.0, (r2["rss_mb"] - r1["rss_mb"]) / (k2 - k1))
                m0 = max(0.0, r1["rss_mb"] - self.base - m_per * k1)
            else:  # streaming: independent of D (measured: 320x256 peaks at 1164 MiB for D = 12 and 40)
                m_per, m0 = 0.0, max(0.0, r2["rss_mb"] - self.base)
            self.fits.append((ph * pw, max(0.0, t1 - t_per * k1), t_per, m0, m_per))
        self.where = " and ".join(f"{pw}x{ph}" for ph, pw in sizes)

    def _at(self, p, i):
        if len(self.fits) == 1:
            return self.fits[0][i] * p / self.fits[0][0]
        (p1, *f1), (p2, *f2) = self.fits[0], self.fits[-1]
        a, b = f1[i - 1], f2[i - 1]
        return max(0.0, b + (b - a) * (p - p2) / (p2 - p1))

    def estimate(self, h, w, d):
        p = h * w
        return dict(time=self._at(p, 1) + self._at(p, 2) * d, per_slice=self._at(p, 2),
                    rss_mb=self.base + self._at(p, 3) + self._at(p, 4) * d)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="estimates only, about a minute")
    ap.add_argument("--infer-views", type=int, default=3)
    ap.add_argument("--max-rss-gb", type=float, default=12.0, help="skip shapes estimated above this peak RSS")
    ap.add_argument("--threads", type=int, default=0,
                    help="torch intra-op threads (default: one per core). On a loaded machine 1 is far "
                         "more stable: OpenMP threads spin-wait for a descheduled partner")
    ap.add_argument("--json", metavar="FILE", help="also write the results as JSON (keys as awmvs bench net --json)")
    ap.add_argument("--one", nargs=6, metavar=("KIND", "H", "W", "V", "DS", "REPS"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    global THREADS
    THREADS = args.threads
    if args.one:
        kind, h, w, v, ds, reps = args.one
        one(kind, int(h), int(w), int(v), [int(x) for x in ds.split(",")], int(reps))
        return

    import torch

    if THREADS:
        torch.set_num_threads(THREADS)
    shapes = []
    for d in (48, 192):
        for v in (3, 7):
            shapes.append(("train", 128, 160, d, v))
    for (w, h) in ((640, 512), (1600, 1200)):
        for d in (128, 512):
            shapes.append(("infer", h, w, d, args.infer_views))

    load_start = os.getloadavg()[0]
    print(f"PyTorch {torch.__version__}, {torch.get_num_threads()} threads, {os.cpu_count()} cores, "
          f"load average {load_start:.1f}; {'quick (estimates only)' if args.quick else 'full'} mode")
    if os.getloadavg()[0] > 0.5 and torch.get_num_threads() > 1:
        print("warning: the machine is busy; with several threads a descheduled OpenMP thread stalls "
              "the others, so timings can be several times too slow (try --threads 1)")
    t_start = time.perf_counter()
    probes = {}
    rows = []
    results = {}
    for kind, h, w, d, v in shapes:
        key = (kind, v)
        if key not in probes:
            # Train shapes are probed at their own size; inference at two sizes, extrapolated
            # linearly in the pixel count (conv cost and activation memory are linear in H·W).
            if kind == "train":
                probes[key] = Probe(kind, v, [(128, 160)], 2, 6)
            else:
                probes[key] = Probe(kind, v, [(128, 160), (256, 320)], 2, 12)
        pr = probes[key]
        est = pr.estimate(h, w, d)
        ms, rss = est["time"] * 1e3, est["rss_mb"]
        note = f"est from D={pr.k1},{pr.k2} at {pr.where}"
        how, reps = "est", None
        if not args.quick:
            if est["time"] > LIMIT_S:
                note = f"skipped: est {est['time']:.0f} s > {LIMIT_S:.0f} s"
            elif est["rss_mb"] > args.max_rss_gb * 1024:
                note = f"skipped: est peak RSS {est['rss_mb'] / 1024:.1f} GiB > {args.max_rss_gb} GiB"
            else:
                reps = int(max(1, min(3, 120 // max(est["time"], 1e-3))))  # plus one warm-up run
                r = run_child(kind, h, w, v, [d], reps, 2 * LIMIT_S)
                if r is None:
                    note = f"timed out after {2 * LIMIT_S:.0f} s"
                else:
                    ms = statistics.median(r["runs"][0]["times"]) * 1e3
                    rss = r["runs"][0]["rss_mb"]
                    note = f"measured, median of {reps}"
                    how = "run"
        rows.append((kind, f"{w}x{h}", d, v, ms, rss, est["per_slice"] * 1e3, note))
        results[f"{kind}_{w}x{h}_d{d}_v{v}"] = dict(
            kind=kind, width=w, height=h, d=d, v=v, ms=ms, rss_mb=rss, how=how, reps=reps, note=note,
            per_slice_ms=est["per_slice"] * 1e3)
        print(f"  {kind:<5} {w}x{h} D={d:<3} V={v}: {ms / 1e3:8.2f} s  ({note})", flush=True)

    print()
    print("| kind | W x H | D | V | ms (median, or est) | peak RSS MiB | est ms / slice | note |")
    print("|---|---|---|---|---|---|---|---|")
    for kind, size, d, v, ms, rss, per, note in rows:
        print(f"| {kind} | {size} | {d} | {v} | {ms:.0f} | {rss:.0f} | {per:.1f} | {note} |")
    print(f"\nbench wall time {time.perf_counter() - t_start:.0f} s, load average {os.getloadavg()[0]:.1f}")
    if args.json:
        report = dict(tool="pytorch", version=torch.__version__, mode="quick" if args.quick else "full",
                      device="cpu", threads=torch.get_num_threads(), load_avg_start=load_start,
                      load_avg_end=os.getloadavg()[0], cases=results)
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
