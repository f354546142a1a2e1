#!/usr/bin/env python3
"""Side-by-side plume throughput: pompy (the public Python port of the
Farrell et al. 2002 filament model) against cpt-simulator's plume.

Installs nothing itself. Set up pompy once, e.g. in a virtualenv:

    pip install pompy==0.1.1 "numpy<2" "scipy<1.12"

then, from the repository root:

    python3 scripts/pompy_bench.py [--filaments 10000] [--pompy-steps 20] [--cpt-steps 300]

Both models run the same configuration as the cpt default scenario: a
380 x 180 m domain (the 300 x 100 m OpArea plus a 40 m margin), a 10 m flow
grid, 5 cm/s toward 135 deg, 3-D centre-relative dispersion, 1 s steps,
about --filaments live filaments. Only the plume and flow updates are timed
(no concentration queries; pompy's model has none in its update). The
script prints pompy's and cpt's filament-steps per second and their ratio.
The cpt side is `cargo bench -p cpt-simulator --bench filaments`.
"""

import argparse
import math
import os
import re
import subprocess
import sys
import time


def pompy_rate(filaments, steps):
    try:
        import numpy as np
        from pompy import models
    except ImportError as e:
        sys.exit(
            f"pompy_bench: {e}; install with: pip install pompy==0.1.1 \"numpy<2\" \"scipy<1.12\""
        )
    speed, direction = 0.05, math.radians(135.0)
    u_av, v_av = speed * math.sin(direction), speed * math.cos(direction)
    region = models.Rectangle(-190.0, 190.0, -90.0, 90.0)
    rng = np.random.RandomState(1)
    wind = models.WindModel(
        region, n_x=39, n_y=19, u_av=u_av, v_av=v_av, k_x=2.0, k_y=2.0,
        noise_gain=0.1, noise_damp=0.3, noise_bandwidth=2 * math.pi / 600.0,
        rng=rng,
    )
    plume = models.PlumeModel(
        region, source_pos=(-90.0, 30.0, 0.0), wind_model=wind,
        model_z_disp=True, centre_rel_diff_scale=0.21,
        puff_init_rad=math.sqrt(0.001), puff_spread_rate=0.0005,
        puff_release_rate=filaments / 3100.0, init_num_puffs=filaments,
        max_num_puffs=2 * filaments, rng=rng,
    )
    dt = 1.0
    fs = 0
    t0 = time.perf_counter()
    for _ in range(steps):
        fs += len(plume.puffs)
        wind.update(dt)
        plume.update(dt)
    e = time.perf_counter() - t0
    print(f"pompy: {len(plume.puffs)} live puffs, {steps} steps of {dt} s in {e:.3f} s")
    return fs / e


def cpt_rate(filaments, steps):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    cmd = [
        "cargo", "bench", "-q", "-p", "cpt-simulator", "--bench", "filaments", "--",
        "--filaments", str(filaments), "--steps", str(steps),
    ]
    out = subprocess.run(cmd, cwd=root, capture_output=True, text=True)
    if out.returncode != 0:
        sys.exit(f"pompy_bench: {' '.join(cmd)} failed:\n{out.stderr}")
    sys.stdout.write("".join(l + "\n" for l in out.stdout.splitlines() if l.startswith("cpt")))
    m = re.search(r"cpt filament-steps/s: ([0-9.eE+-]+)", out.stdout)
    if not m:
        sys.exit(f"pompy_bench: no rate in cpt output:\n{out.stdout}")
    return float(m.group(1))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--filaments", type=int, default=10000)
    ap.add_argument("--pompy-steps", type=int, default=20)
    ap.add_argument("--cpt-steps", type=int, default=300)
    a = ap.parse_args()
    p = pompy_rate(a.filaments, a.pompy_steps)
    c = cpt_rate(a.filaments, a.cpt_steps)
    print(f"{'model':<8}{'filament-steps/s':>20}")
    print(f"{'pompy':<8}{p:>20.3e}")
    print(f"{'cpt':<8}{c:>20.3e}")
    print(f"cpt / pompy = {c / p:.0f}x")


if __name__ == "__main__":
    main()
