#!/usr/bin/env python3
"""Draws the scenario maps and the small verification maps as rectangles and writes them as
claimnav map files (docs/map-format.md). The TOML files are the source of truth; this script
records how they were laid out and can redraw them:

    python3 scenarios/make_maps.py        # rewrites scenarios/*.toml and tests/maps/*.toml

Conventions: x east, y north, metres. Single lanes are 0.8 m wide (two 0.3 m robots cannot pass
in one); two-lane corridors are 1.6 m wide super-areas with one-way lane sub-areas (right-hand
traffic). Junctions do not allow waiting. Interface segments are the shared edge of the two
rectangles; boundaries are the outer edges of top-level areas not covered by an interface.
"""
import os

LANE = 0.8


class Map:
    def __init__(self, name, comment):
        self.name, self.comment = name, comment
        self.areas, self.links = [], []

    def area(self, id, x0, y0, x1, y1, **props):
        self.areas.append(dict(id=id, r=(x0, y0, x1, y1), **props))
        return id

    def link(self, a, b):
        self.links.append((a, b))

    def rect(self, id):
        return next(a["r"] for a in self.areas if a["id"] == id)

    def shared_edge(self, a, b):
        (ax0, ay0, ax1, ay1), (bx0, by0, bx1, by1) = self.rect(a), self.rect(b)
        eps = 1e-9
        for x in (ax0, ax1):
            if abs(x - bx0) < eps or abs(x - bx1) < eps:
                lo, hi = max(ay0, by0), min(ay1, by1)
                if hi - lo > eps:
                    return ((x, lo), (x, hi))
        for y in (ay0, ay1):
            if abs(y - by0) < eps or abs(y - by1) < eps:
                lo, hi = max(ax0, bx0), min(ax1, bx1)
                if hi - lo > eps:
                    return ((lo, y), (hi, y))
        raise ValueError(f"{self.name}: {a} and {b} share no edge")

    def walls(self):
        """Edges of top-level areas minus the parts any interface covers."""
        segs = [self.shared_edge(a, b) for a, b in self.links]
        out = []
        for ar in self.areas:
            if ar.get("parent"):
                continue
            x0, y0, x1, y1 = ar["r"]
            edges = [((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))]
            for (p, q) in edges:
                horiz = abs(p[1] - q[1]) < 1e-9
                c = p[1] if horiz else p[0]
                lo, hi = sorted((p[0], q[0]) if horiz else (p[1], q[1]))
                cut = []
                for (s, t) in segs:
                    if horiz and abs(s[1] - c) < 1e-9 and abs(t[1] - c) < 1e-9:
                        cut.append(tuple(sorted((s[0], t[0]))))
                    if not horiz and abs(s[0] - c) < 1e-9 and abs(t[0] - c) < 1e-9:
                        cut.append(tuple(sorted((s[1], t[1]))))
                # Parts of this edge shared with another top-level area's edge are not walls either
                # (they are interfaces or internal edges between areas with no interface).
                pieces = [(lo, hi)]
                for (a, b) in sorted(cut):
                    nxt = []
                    for (u, w) in pieces:
                        if b <= u + 1e-9 or a >= w - 1e-9:
                            nxt.append((u, w))
                            continue
                        if a > u + 1e-9:
                            nxt.append((u, a))
                        if b < w - 1e-9:
                            nxt.append((b, w))
                    pieces = nxt
                for (u, w) in pieces:
                    if w - u > 1e-6:
                        s = ((u, c), (w, c)) if horiz else ((c, u), (c, w))
                        out.append((ar["id"], s))
        return out

    def toml(self):
        f = lambda v: f"{v + 0.0:g}"  # + 0.0 turns -0.0 into 0
        pt = lambda p: f"[{f(p[0])}, {f(p[1])}]"
        lines = [f"# {l}".rstrip() for l in self.comment.strip().splitlines()]
        lines += ["# Drawn by scenarios/make_maps.py; units: metres, x east, y north.", "", f'name = "{self.name}"', ""]
        for a in self.areas:
            x0, y0, x1, y1 = a["r"]
            lines.append("[[area]]")
            lines.append(f'id = "{a["id"]}"')
            lines.append(f"polygon = [{pt((x0, y0))}, {pt((x1, y0))}, {pt((x1, y1))}, {pt((x0, y1))}]")
            if a.get("parent"):
                lines.append(f'parent = "{a["parent"]}"')
            for key in ("speed_limit_mps",):
                if key in a:
                    lines.append(f"{key} = {f(a[key])}")
            if a.get("wait") is False:
                lines.append("wait = false")
            if a.get("station"):
                lines.append("station = true")
            if a.get("one_way"):
                lines.append(f"one_way = {pt(a['one_way'])}")
            if a.get("single_robot"):
                lines.append("single_robot = true")
            if a.get("capacity", 1) != 1:
                lines.append(f"capacity = {a['capacity']}")
            lines.append("")
        for i, (a, b) in enumerate(self.links):
            s, t = self.shared_edge(a, b)
            lines += ["[[interface]]", f'id = "I_{a}_{b}"', f'areas = ["{a}", "{b}"]', f"segment = [{pt(s)}, {pt(t)}]", ""]
        for i, (a, (s, t)) in enumerate(self.walls()):
            lines += ["[[boundary]]", f'id = "wall{i}"', f'areas = ["{a}"]', f"segment = [{pt(s)}, {pt(t)}]", ""]
        return "\n".join(lines)


def two_lane(m, id, x0, y0, x1, speed=None):
    """A two-lane east–west corridor from x0 to x1 at y0..y0+1.6: eastbound south lane, westbound north."""
    extra = {"speed_limit_mps": speed} if speed else {}
    m.area(id, x0, y0, x1, y0 + 2 * LANE, **extra)
    m.area(id + "e", x0, y0, x1, y0 + LANE, parent=id, one_way=(1, 0))
    m.area(id + "w", x0, y0 + LANE, x1, y0 + 2 * LANE, parent=id, one_way=(-1, 0))
    return id + "e", id + "w"


def junction(m, id, x, y):
    """A 1.6 m square junction of two-lane corridors at (x, y): a super-area with a south half
    (`id`s, which the eastbound lane crosses) and a north half (`id`n, the westbound lane), so that
    robots crossing in opposite directions hold one half each. Neither allows waiting."""
    m.area(id, x, y, x + 2 * LANE, y + 2 * LANE, wait=False)
    m.area(id + "s", x, y, x + 2 * LANE, y + LANE, parent=id, wait=False)
    m.area(id + "n", x, y + LANE, x + 2 * LANE, y + 2 * LANE, parent=id, wait=False)
    m.link(id + "s", id + "n")
    return id + "s", id + "n"


def join_lanes(m, left, corridor, right):
    """Links a corridor's lanes to the junctions at its ends: `left` and `right` are junction
    ids (made by `junction`, each lane meets the half it lines up with) or plain areas."""
    e, w = corridor
    halves = lambda j: (j + "s", j + "n") if any(a["id"] == j + "s" for a in m.areas) else (j, j)
    if left:
        ls, ln = halves(left)
        m.link(ls, e)
        m.link(ln, w)
    if right:
        rs, rn = halves(right)
        m.link(e, rs)
        m.link(w, rn)


def t_junction_small():
    m = Map("t-junction-small", "Small T-junction for exhaustive verification: arms of two single-lane cells.")
    m.area("J", 2.0, 0.0, 2.8, 0.8, wait=False)
    m.area("W1", 1.0, 0.0, 2.0, 0.8, station=True)
    m.area("W2", 0.0, 0.0, 1.0, 0.8, station=True)
    m.area("E1", 2.8, 0.0, 3.8, 0.8, station=True)
    m.area("E2", 3.8, 0.0, 4.8, 0.8, station=True)
    m.area("S1", 2.0, -1.0, 2.8, 0.0, station=True)
    m.area("S2", 2.0, -2.0, 2.8, -1.0, station=True)
    for a, b in [("W2", "W1"), ("W1", "J"), ("J", "E1"), ("E1", "E2"), ("J", "S1"), ("S1", "S2")]:
        m.link(a, b)
    return m


def dead_end_small():
    m = Map("dead-end-small", "Dead-end corridor with parking pockets, entered from a hall, for exhaustive verification.")
    m.area("H", 0.0, 0.0, 1.2, 1.6, station=True)
    m.area("C0", 1.2, 0.4, 2.2, 1.2, wait=False)
    m.area("C1", 2.2, 0.4, 3.2, 1.2, station=True)
    m.area("C2", 3.2, 0.4, 4.2, 1.2, wait=False)
    m.area("C3", 4.2, 0.4, 5.2, 1.2, station=True)
    m.area("P1", 2.2, 1.2, 3.2, 2.0, station=True)
    m.area("P2", 3.2, -0.4, 4.2, 0.4, station=True)
    for a, b in [("H", "C0"), ("C0", "C1"), ("C1", "C2"), ("C2", "C3"), ("C1", "P1"), ("C2", "P2")]:
        m.link(a, b)
    return m


def two_lane_small():
    m = Map("two-lane-small", "A two-lane corridor S0 (super-area) with one-way lane sub-areas S0e/S0w between two junctions.")
    m.area("WJ", 0.0, 0.0, 1.0, 1.6, wait=False)
    lanes = two_lane(m, "S0", 1.0, 0.0, 3.0)
    m.area("EJ", 3.0, 0.0, 4.0, 1.6, wait=False)
    m.area("WN", 0.1, 1.6, 0.9, 2.6, station=True)
    m.area("WS", 0.1, -1.0, 0.9, 0.0, station=True)
    m.area("EN", 3.1, 1.6, 3.9, 2.6, station=True)
    m.area("ES", 3.1, -1.0, 3.9, 0.0, station=True)
    join_lanes(m, "WJ", lanes, "EJ")
    for a, b in [("WN", "WJ"), ("WS", "WJ"), ("EN", "EJ"), ("ES", "EJ")]:
        m.link(a, b)
    return m


def split_junction_small():
    m = Map("split-junction-small", """The two-lane corridor of two-lane-small between two junctions split into a south and a north
half (as on S2-S4 and xl), for exhaustive verification: robots crossing in opposite directions
hold one half each, a robot turning holds both.""")
    wj = junction(m, "WJ", 0.0, 0.0)
    lanes = two_lane(m, "S0", 1.6, 0.0, 3.6)
    ej = junction(m, "EJ", 3.6, 0.0)
    m.area("WN", 0.4, 1.6, 1.2, 2.6, station=True)
    m.area("WS", 0.4, -1.0, 1.2, 0.0, station=True)
    m.area("EN", 4.0, 1.6, 4.8, 2.6, station=True)
    m.area("ES", 4.0, -1.0, 4.8, 0.0, station=True)
    join_lanes(m, "WJ", lanes, "EJ")
    for a, b in [("WN", wj[1]), ("WS", wj[0]), ("EN", ej[1]), ("ES", ej[0])]:
        m.link(a, b)
    return m


def single_lane_small(capacity=False):
    """The single-lane map; with `capacity` its middle cells and west hall get room for several."""
    if capacity:
        m = Map("capacity-small", """The single-lane map's corridor with its middle cells two robots wide as a whole
(`capacity = 2`: two robots may be in one at once, merging into it or going the same way, never
passing each other head-on) and a hall for three at its west end, for exhaustive verification of
areas with room for several robots.""")
    else:
        m = Map("single-lane-small", """A single-lane corridor (0.8 m wide) of four cells between two halls, with a pocket north of
its second cell and one south of its third, for exhaustive verification with same-direction
following: several robots go one way, one the other.""")
    room = (lambda k: k) if capacity else (lambda k: 1)
    m.area("W", -1.2, -0.4, 0.0, 1.2, station=True, capacity=room(3))
    for k in range(4):
        m.area(f"L{k}", 1.2 * k, 0.0, 1.2 * (k + 1), LANE, capacity=room(2 if k in (1, 2) else 1))
    m.area("E", 4.8, -0.4, 6.0, 1.2, station=True)
    m.area("PN", 1.2, LANE, 2.4, 2 * LANE, station=True)
    m.area("PS", 2.4, -LANE, 3.6, 0.0, station=True)
    for a, b in [("W", "L0"), ("L0", "L1"), ("L1", "L2"), ("L2", "L3"), ("L3", "E"), ("L1", "PN"), ("L2", "PS")]:
        m.link(a, b)
    return m


def s1():
    m = Map("s1", """Scenario S1: a T-junction with single-lane corridors (0.8 m wide), 3 robots.
Three arms of three cells meet at junction J; each arm ends in a station and has a side pocket
station on its middle cell: 6 stations.""")
    m.area("J", 0.0, 0.0, LANE, LANE, wait=False)
    for k in range(1, 4):
        m.area(f"W{k}", -1.2 * k, 0.0, -1.2 * (k - 1), LANE, station=(k == 3))
        m.area(f"E{k}", LANE + 1.2 * (k - 1), 0.0, LANE + 1.2 * k, LANE, station=(k == 3))
        m.area(f"S{k}", 0.0, -1.2 * k, LANE, -1.2 * (k - 1), station=(k == 3))
    m.area("PW", -2.4, LANE, -1.2, 2 * LANE, station=True)
    m.area("PE", LANE + 1.2, -LANE, LANE + 2.4, 0.0, station=True)
    m.area("PS", LANE, -2.4, 2 * LANE, -1.2, station=True)
    m.link("W1", "J"); m.link("J", "E1"); m.link("J", "S1")
    for k in (1, 2):
        m.link(f"W{k+1}", f"W{k}"); m.link(f"E{k}", f"E{k+1}"); m.link(f"S{k}", f"S{k+1}")
    m.link("W2", "PW"); m.link("E2", "PE"); m.link("S2", "PS")
    return m


def warehouse(name, comment):
    """S2/S3: a two-lane main corridor with four junctions, single-lane aisles south, docks north."""
    m = Map(name, comment)
    jx = [0.0, 3.6, 7.2, 10.8]
    y0 = 4.0
    halves = [junction(m, f"J{k}", x, y0) for k, x in enumerate(jx)]
    for k in range(3):
        lanes = two_lane(m, f"C{k}{k+1}", jx[k] + 1.6, y0, jx[k + 1])
        join_lanes(m, f"J{k}", lanes, f"J{k+1}")
    for k, x in enumerate(jx):
        ax = x + 0.4
        m.area(f"A{k}1", ax, 2.8, ax + LANE, y0)
        m.area(f"A{k}2", ax, 1.6, ax + LANE, 2.8)
        m.area(f"A{k}3", ax, 0.4, ax + LANE, 1.6, station=True)
        m.area(f"P{k}", ax + LANE, 1.6, ax + 2 * LANE, 2.8, station=True)
        m.area(f"N{k}", ax, y0 + 1.6, ax + LANE, y0 + 2.8, station=True)
        js, jn = halves[k]
        m.link(f"A{k}1", js); m.link(f"A{k}2", f"A{k}1"); m.link(f"A{k}3", f"A{k}2")
        m.link(f"A{k}2", f"P{k}"); m.link(jn, f"N{k}")
    return m


def s4():
    m = Map("s4", """Scenario S4: a larger warehouse, 12 robots. Two two-lane corridors (north, south) with
five junctions each, joined by three single-lane aisles (loops), docks north and south of the
corridors, parking pockets along the outer aisles. The middle aisle has a divider zone pair: the
zone D with one-way halves Dn (northbound) and Ds (southbound) admits one robot at a time
(single_robot).""")
    jx = [0.0, 3.6, 7.2, 10.8, 14.4]
    yn, ys = 6.4, 0.0
    for k, x in enumerate(jx):
        junction(m, f"J{k}", x, yn)
        junction(m, f"K{k}", x, ys)
        m.area(f"N{k}", x + 0.4, yn + 1.6, x + 1.2, yn + 2.8, station=True)
        m.area(f"S{k}", x + 0.4, ys - 1.2, x + 1.2, ys, station=True)
        m.link(f"J{k}n", f"N{k}"); m.link(f"K{k}s", f"S{k}")
    for k in range(4):
        join_lanes(m, f"J{k}", two_lane(m, f"NC{k}{k+1}", jx[k] + 1.6, yn, jx[k + 1]), f"J{k+1}")
        join_lanes(m, f"K{k}", two_lane(m, f"SC{k}{k+1}", jx[k] + 1.6, ys, jx[k + 1]), f"K{k+1}")
    for k in (0, 4):
        x = jx[k] + 0.4
        m.area(f"A{k}a", x, 1.6, x + LANE, 3.2)
        m.area(f"A{k}b", x, 3.2, x + LANE, 4.8)
        m.area(f"A{k}c", x, 4.8, x + LANE, yn)
        side = -LANE if k == 0 else LANE
        px = x + (side if side < 0 else LANE)
        m.area(f"P{k}a", px, 1.6, px + LANE, 3.2, station=True)
        m.area(f"P{k}c", px, 4.8, px + LANE, yn, station=True)
        m.link(f"K{k}n", f"A{k}a"); m.link(f"A{k}a", f"A{k}b"); m.link(f"A{k}b", f"A{k}c"); m.link(f"A{k}c", f"J{k}s")
        m.link(f"A{k}a", f"P{k}a"); m.link(f"A{k}c", f"P{k}c")
    x = jx[2]
    m.area("A2a", x, 1.6, x + 1.6, 2.8)
    m.area("D", x, 2.8, x + 1.6, 5.2, single_robot=True, speed_limit_mps=0.3)
    m.area("Dn", x, 2.8, x + LANE, 5.2, parent="D", one_way=(0, 1))
    m.area("Ds", x + LANE, 2.8, x + 1.6, 5.2, parent="D", one_way=(0, -1))
    m.area("A2c", x, 5.2, x + 1.6, yn)
    m.link("K2n", "A2a"); m.link("A2a", "Dn"); m.link("A2a", "Ds"); m.link("Dn", "A2c"); m.link("Ds", "A2c"); m.link("A2c", "J2s")
    return m


def xl(n_blocks=6):
    m = Map("xl", f"""A large warehouse for scale tests (30+ robots): a two-lane ring road around {n_blocks} blocks of
docks, i.e. two two-lane corridors (north, south) with {n_blocks + 1} junctions each, single-lane aisles
between every pair of junctions, and docks and pockets as stations.""")
    step = 3.6
    jx = [k * step for k in range(n_blocks + 1)]
    yn, ys = 6.4, 0.0
    for k, x in enumerate(jx):
        junction(m, f"J{k}", x, yn)
        junction(m, f"K{k}", x, ys)
        m.area(f"N{k}a", x + 0.0, yn + 1.6, x + LANE, yn + 2.8, station=True)
        m.area(f"N{k}b", x + LANE, yn + 1.6, x + 1.6, yn + 2.8, station=True)
        m.area(f"S{k}a", x + 0.0, ys - 1.2, x + LANE, ys, station=True)
        m.area(f"S{k}b", x + LANE, ys - 1.2, x + 1.6, ys, station=True)
        m.link(f"J{k}n", f"N{k}a"); m.link(f"J{k}n", f"N{k}b"); m.link(f"K{k}s", f"S{k}a"); m.link(f"K{k}s", f"S{k}b")
        ax = x + 0.4
        m.area(f"A{k}a", ax, 1.6, ax + LANE, 3.2)
        m.area(f"A{k}b", ax, 3.2, ax + LANE, 4.8)
        m.area(f"A{k}c", ax, 4.8, ax + LANE, yn)
        m.area(f"P{k}", ax + LANE, 3.2, ax + 2 * LANE, 4.8, station=True)
        m.link(f"K{k}n", f"A{k}a"); m.link(f"A{k}a", f"A{k}b"); m.link(f"A{k}b", f"A{k}c"); m.link(f"A{k}c", f"J{k}s")
        m.area(f"Q{k}", ax - LANE, 4.8, ax, yn, station=True)
        m.link(f"A{k}b", f"P{k}"); m.link(f"A{k}c", f"Q{k}")
    for k in range(n_blocks):
        join_lanes(m, f"J{k}", two_lane(m, f"NC{k}", jx[k] + 1.6, yn, jx[k + 1]), f"J{k+1}")
        join_lanes(m, f"K{k}", two_lane(m, f"SC{k}", jx[k] + 1.6, ys, jx[k + 1]), f"K{k+1}")
    return m


def main():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = {
        "scenarios/s1.toml": s1(),
        "scenarios/s2.toml": warehouse("s2", "Scenario S2: warehouse, 6 robots. A two-lane main corridor (super-areas C01, C12, C23 with\none-way lanes) joins four junctions; single-lane aisles lead south to an end station and a\nside pocket; docks lie north of each junction: 12 stations."),
        "scenarios/s3.toml": warehouse("s3", "Scenario S3: the warehouse of S2 with 9 robots (same map, more robots)."),
        "scenarios/s4.toml": s4(),
        "scenarios/xl.toml": xl(),
        "tests/maps/t_junction.toml": t_junction_small(),
        "tests/maps/dead_end.toml": dead_end_small(),
        "tests/maps/two_lane.toml": two_lane_small(),
        "tests/maps/single_lane.toml": single_lane_small(),
        "tests/maps/split_junction.toml": split_junction_small(),
        "tests/maps/capacity.toml": single_lane_small(capacity=True),
    }
    for path, m in out.items():
        full = os.path.join(root, path)
        os.makedirs(os.path.dirname(full), exist_ok=True)
        with open(full, "w") as fh:
            fh.write(m.toml())
        print("wrote", path)


if __name__ == "__main__":
    main()
