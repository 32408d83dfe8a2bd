"""Draws docs/img/scale.svg: what grows with the fleet, robots on a log x-axis. Four panels: the
claim update (mean per crossing over a whole run, `update_profile`), one simulator tick
(`cargo bench -p claimnav-sim --bench tick`), each agent process's CPU and the pose→command
latency at wall-clock pace (the runs of scripts/scale-processes.sh, read from the JSON file it
writes). The first two are the figures of docs/BENCHMARKS.md, passed here as they are there.
With ROUTED.jsonl (the same runs through a Zenoh router: CLAIMNAV_SCALE_ARGS=--router) the
last two panels show those too, dashed.
Usage: python3 scripts/plot_scale.py RUNS.jsonl OUT.svg [ROUTED.jsonl]"""

import math
import sys

from scale_row import read_runs

# docs/BENCHMARKS.md, "One claim update" (whole-run means) and "One simulator tick".
CLAIM_UPDATE_MS = [(12, 0.002), (100, 0.035), (300, 0.123), (1000, 1.013)]
SIM_TICK_US = [(12, 5.75), (30, 16.0), (100, 45.7), (300, 145.0)]


def runs(path):
    out = [v for v in read_runs(open(path).read()) if "crashed" not in v]
    if not out:
        sys.exit("plot_scale: no run in " + path)
    return out


def panel(x0, y0, w, h, title, unit, series, ref=None):
    """One panel: series = [(label, colour, [(robots, value)])]; ref = (value, label)."""
    xs = [x for _, _, pts in series for x, _ in pts]
    ys = [y for _, _, pts in series for _, y in pts] + ([ref[0]] if ref else [])
    lx0, lx1 = math.log10(8), math.log10(max(xs) * 1.3)
    ymax = max(ys) * 1.15
    px = lambda x: x0 + 50 + (math.log10(x) - lx0) / (lx1 - lx0) * (w - 70)
    py = lambda y: y0 + h - 30 - y / ymax * (h - 60)
    s = [f'<text x="{x0 + w / 2}" y="{y0 + 16}" text-anchor="middle" font-weight="bold">{title}</text>']
    s.append(f'<line x1="{x0 + 50}" y1="{py(0)}" x2="{x0 + w - 20}" y2="{py(0)}" stroke="black"/>')
    s.append(f'<line x1="{x0 + 50}" y1="{py(0)}" x2="{x0 + 50}" y2="{y0 + 30}" stroke="black"/>')
    for t in [10, 30, 100, 300, 1000]:
        if math.log10(t) <= lx1:
            s.append(f'<text x="{px(t)}" y="{py(0) + 14}" text-anchor="middle">{t}</text>')
    for k in range(5):
        y = ymax / 1.15 * k / 4
        s.append(f'<text x="{x0 + 46}" y="{py(y) + 4}" text-anchor="end">{y:.3g}</text>')
    s.append(f'<text x="{x0 + 12}" y="{y0 + h / 2}" transform="rotate(-90 {x0 + 12} {y0 + h / 2})" text-anchor="middle">{unit}</text>')
    s.append(f'<text x="{x0 + w / 2}" y="{y0 + h - 2}" text-anchor="middle">robots</text>')
    if ref:
        s.append(f'<line x1="{x0 + 50}" y1="{py(ref[0])}" x2="{x0 + w - 20}" y2="{py(ref[0])}" stroke="grey" stroke-dasharray="4 3"/>')
        s.append(f'<text x="{x0 + w - 22}" y="{py(ref[0]) - 4}" text-anchor="end" fill="grey">{ref[1]}</text>')
    for i, (label, colour, pts) in enumerate(series):
        d = " ".join(f"{px(x):.1f},{py(y):.1f}" for x, y in pts)
        dash = ' stroke-dasharray="6 3"' if "zenohd" in label else ""
        s.append(f'<polyline points="{d}" fill="none" stroke="{colour}" stroke-width="2"{dash}/>')
        s += [f'<circle cx="{px(x):.1f}" cy="{py(y):.1f}" r="3" fill="{colour}"/>' for x, y in pts]
        s.append(f'<text x="{x0 + 60}" y="{y0 + 34 + 14 * i}" fill="{colour}">{label}</text>')
    return s


def main():
    if len(sys.argv) not in (3, 4):
        sys.exit(__doc__)
    n = lambda v: v["robots"]
    cpu_of = lambda vs: [(n(v), v["transport"]["agent_cpu_pct_of_wall"]["avg"]) for v in vs]
    lat_of = lambda vs, q: [(n(v), v["transport"]["pose_to_command_ms"][q]) for v in vs]
    vs = runs(sys.argv[1])
    cpu_series = [("CPU, avg over agents (mesh of peers)", "#9467bd", cpu_of(vs))]
    lat_series = [("p50, mesh", "#ff7f0e", lat_of(vs, "p50")), ("p99, mesh", "#d62728", lat_of(vs, "p99"))]
    if len(sys.argv) == 4:
        routed = runs(sys.argv[3])
        if not all(v["transport"].get("router") for v in routed):
            sys.exit("plot_scale: a run of " + sys.argv[3] + " had no router")
        cpu_series.append(("CPU, avg over agents, through zenohd", "#8c564b", cpu_of(routed)))
        lat_series += [("p50 through zenohd", "#ff7f0e", lat_of(routed, "p50")),
                       ("p99 through zenohd", "#d62728", lat_of(routed, "p99"))]
    w, h = 440, 260
    s = ['<svg xmlns="http://www.w3.org/2000/svg" width="880" height="520" font-family="sans-serif" font-size="11">',
         '<rect width="100%" height="100%" fill="white"/>']
    s += panel(0, 0, w, h, "Claim update (mean per crossing, whole run)", "ms", [("in process", "#1f77b4", CLAIM_UPDATE_MS)])
    s += panel(w, 0, w, h, "One simulator tick (50 Hz)", "µs", [("in process", "#2ca02c", SIM_TICK_US)])
    s += panel(0, h, w, h, "Each agent process, wall-clock pace", "% of one core", cpu_series)
    s += panel(w, h, w, h, "Pose → command, wall-clock pace, two cores", "ms",
               lat_series, ref=(200.0, "control period"))
    s.append("</svg>")
    open(sys.argv[2], "w").write("\n".join(s) + "\n")


if __name__ == "__main__":
    main()
