"""Top view benchmark: laying out and writing a robot's top view (``rpdstore.topview``).

usage: bench_topview.py [--rounds R]

For robots of 16, 50, 100 and 200 devices (a ring of sonars on a 0.55 m footprint,
three rows deep, plus three at one spot), the best of R rounds (default 5) of
``topview.layout`` + ``topview_svg.render`` as the editor's robot page draws it, and
how many labels went to the key.  Target: under 20 ms at 16 devices (a real robot),
under 200 ms at 100.
"""

from __future__ import annotations

import argparse
import math
import time

from _timing import peak_rss

from rpdstore import topview, topview_svg

FOOTPRINT = [(0.3, 0.22), (0.3, -0.22), (-0.25, -0.22), (-0.25, 0.22)]


def robot(n: int) -> list[topview.Device]:
    out = []
    for i in range(n - 3):
        a = 2 * math.pi * i / (n - 3)
        grow = 1 + 0.1 * (i % 3)
        x, y = 0.28 * math.cos(a) * grow, 0.2 * math.sin(a) * grow
        out.append(topview.Device(str(i), "sonar", f"{i} sonar (HAD_SONAR:{i})", x, y, a))
    for k, kind in enumerate(("camera", "gps", "imu")):
        out.append(topview.Device(str(n - 3 + k), kind, f"{n - 3 + k} {kind}", 0.1, 0.0, 0.0))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    print(f"{'devices':>8} {'best ms':>8} {'in key':>7}  peak RSS (this process, _timing)")
    for n in (16, 50, 100, 200):
        devices = robot(n)
        best = math.inf
        in_key = 0
        with peak_rss() as peak:
            for _ in range(args.rounds):
                t = time.perf_counter()
                scene = topview.layout("R", FOOTPRINT, devices)
                topview_svg.render(scene)
                best = min(best, time.perf_counter() - t)
                in_key = len(scene.in_key)
        print(f"{n:>8} {best * 1000:>8.1f} {in_key:>7}  {peak}")


if __name__ == "__main__":
    main()
