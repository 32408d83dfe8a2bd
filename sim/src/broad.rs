//! The broad phase of contact detection: a uniform grid over the map's bounding box, so that
//! a tick asks parry only about robot pairs, walls and areas near each robot, not all of them
//! (issue 16: the sim's cost per tick must not grow with the square of the fleet).
//!
//! Static items (walls, areas) are binned once by their bounding boxes; robots are binned every
//! tick by their centres, sorted by cell. Coordinates outside the map's box are clamped to its
//! border cells: clamping never moves two points further apart in cells than in metres, so no
//! pair within one cell size of each other is missed, and a disc beyond the box can only meet
//! items binned in its border cells.

use claimnav_map::Vec2;

/// An axis-aligned box, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Aabb {
    pub min: Vec2,
    pub max: Vec2,
}

impl Aabb {
    pub fn of_points(points: impl IntoIterator<Item = Vec2>) -> Option<Self> {
        let mut it = points.into_iter();
        let first = it.next()?;
        Some(it.fold(
            Self {
                min: first,
                max: first,
            },
            |b, p| Self {
                min: Vec2::new(b.min.x.min(p.x), b.min.y.min(p.y)),
                max: Vec2::new(b.max.x.max(p.x), b.max.y.max(p.y)),
            },
        ))
    }

    pub fn around(c: Vec2, r: f64) -> Self {
        Self {
            min: Vec2::new(c.x - r, c.y - r),
            max: Vec2::new(c.x + r, c.y + r),
        }
    }
}

/// Cells of `cell_m` over a box; each cell lists the static items whose boxes overlap it.
#[derive(Debug, Clone)]
pub(crate) struct Grid {
    origin: Vec2,
    cell_m: f64,
    cols: usize,
    rows: usize,
    /// Compressed rows: the items of cell `c` are `items[start[c]..start[c + 1]]`, ascending.
    start: Vec<usize>,
    items: Vec<u32>,
}

impl Grid {
    /// A grid of `cell_m` cells over `bounds` holding items with the given boxes (index = item).
    pub fn new(bounds: Aabb, cell_m: f64, boxes: &[Aabb]) -> Self {
        let cell_m = if cell_m.is_finite() && cell_m > 0.0 {
            cell_m
        } else {
            1.0
        };
        let span = |lo: f64, hi: f64| (((hi - lo) / cell_m).floor() as usize).saturating_add(1);
        // A map is at most a few hundred metres across; the cap keeps a corrupt extent from
        // asking for memory we do not have (what lies beyond it is clamped into the border
        // cells, which keeps every query exact, only slower there).
        let (cols, rows) = (
            span(bounds.min.x, bounds.max.x).min(4096),
            span(bounds.min.y, bounds.max.y).min(4096),
        );
        let mut g = Self {
            origin: bounds.min,
            cell_m,
            cols,
            rows,
            start: Vec::new(),
            items: Vec::new(),
        };
        let mut count = vec![0usize; cols * rows + 1];
        for b in boxes {
            g.for_cells(*b, |c| count[c + 1] += 1);
        }
        for c in 1..count.len() {
            count[c] += count[c - 1];
        }
        let mut fill = count.clone();
        let mut items = vec![0u32; count[cols * rows]];
        for (i, b) in boxes.iter().enumerate() {
            g.for_cells(*b, |c| {
                items[fill[c]] = i as u32;
                fill[c] += 1;
            });
        }
        g.start = count;
        g.items = items;
        g
    }

    /// The (column, row) of a point, clamped to the grid.
    pub fn cell_of(&self, p: Vec2) -> (usize, usize) {
        let k = |x: f64, o: f64, n: usize| {
            let f = ((x - o) / self.cell_m).floor();
            if f.is_nan() || f < 0.0 {
                0
            } else {
                (f as usize).min(n - 1)
            }
        };
        (
            k(p.x, self.origin.x, self.cols),
            k(p.y, self.origin.y, self.rows),
        )
    }

    pub fn index(&self, (c, r): (usize, usize)) -> usize {
        r * self.cols + c
    }

    /// Every cell a box overlaps (clamped to the grid).
    fn for_cells(&self, b: Aabb, mut f: impl FnMut(usize)) {
        let (c0, r0) = self.cell_of(b.min);
        let (c1, r1) = self.cell_of(b.max);
        for r in r0..=r1 {
            for c in c0..=c1 {
                f(r * self.cols + c);
            }
        }
    }

    /// The static items whose boxes may overlap `b`, ascending and without repeats, into `out`.
    pub fn query(&self, b: Aabb, out: &mut Vec<u32>) {
        out.clear();
        self.for_cells(b, |c| {
            out.extend_from_slice(&self.items[self.start[c]..self.start[c + 1]]);
        });
        out.sort_unstable();
        out.dedup();
    }

    /// The cells next to `(c, r)` and itself, clamped to the grid.
    pub fn neighbourhood(&self, (c, r): (usize, usize)) -> impl Iterator<Item = usize> + '_ {
        let cs = c.saturating_sub(1)..=(c + 1).min(self.cols - 1);
        let rs = r.saturating_sub(1)..=(r + 1).min(self.rows - 1);
        rs.flat_map(move |r| cs.clone().map(move |c| r * self.cols + c))
    }
}

/// Robots binned by cell for one tick: a list per cell, linked through the robots, so that
/// binning costs one step per robot and clearing only the cells robots were in (not the grid).
#[derive(Debug, Clone)]
pub(crate) struct Bins {
    /// Per cell: the last robot put in it, or `NONE`.
    head: Vec<u32>,
    /// Per robot: the robot put in the same cell before it, or `NONE`.
    next: Vec<u32>,
    /// Per robot: its cell.
    cells: Vec<usize>,
}

const NONE: u32 = u32::MAX;

impl Bins {
    pub fn new(grid: &Grid) -> Self {
        Self {
            head: vec![NONE; grid.cols * grid.rows],
            next: Vec::new(),
            cells: Vec::new(),
        }
    }

    pub fn fill(&mut self, grid: &Grid, centres: impl Iterator<Item = Vec2>) {
        for &c in &self.cells {
            self.head[c] = NONE;
        }
        self.cells.clear();
        self.next.clear();
        for (i, p) in centres.enumerate() {
            let c = grid.index(grid.cell_of(p));
            self.cells.push(c);
            self.next.push(self.head[c]);
            self.head[c] = i as u32;
        }
    }

    /// The robots whose centres lie in cell `cell` (latest first).
    pub fn in_cell(&self, cell: usize) -> impl Iterator<Item = usize> + '_ {
        let mut at = self.head.get(cell).copied().unwrap_or(NONE);
        std::iter::from_fn(move || {
            (at != NONE).then(|| {
                let i = at as usize;
                at = self.next[i];
                i
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn b(x0: f64, y0: f64, x1: f64, y1: f64) -> Aabb {
        Aabb {
            min: Vec2::new(x0, y0),
            max: Vec2::new(x1, y1),
        }
    }

    #[test]
    fn a_query_finds_every_item_whose_box_overlaps_and_clamps_outside_points() {
        let items = [
            b(0.0, 0.0, 0.5, 0.5),
            b(3.0, 0.0, 3.2, 9.0),
            b(8.0, 8.0, 9.0, 9.0),
        ];
        let g = Grid::new(b(0.0, 0.0, 9.0, 9.0), 1.0, &items);
        let mut out = Vec::new();
        g.query(b(2.9, 4.0, 3.1, 4.2), &mut out);
        assert_eq!(out, vec![1]);
        g.query(b(-5.0, -5.0, 0.1, 0.1), &mut out);
        assert_eq!(out, vec![0], "a box beyond the grid meets its border cells");
        g.query(b(20.0, 20.0, 21.0, 21.0), &mut out);
        assert_eq!(out, vec![2]);
        g.query(b(-1.0, -1.0, 10.0, 10.0), &mut out);
        assert_eq!(out, vec![0, 1, 2], "each item once");
    }

    #[test]
    fn robots_in_a_cell_are_found_by_cell() {
        let g = Grid::new(b(0.0, 0.0, 4.0, 4.0), 1.0, &[]);
        let mut bins = Bins::new(&g);
        let pts = [
            Vec2::new(0.5, 0.5),
            Vec2::new(3.5, 3.5),
            Vec2::new(0.2, 0.9),
            Vec2::new(-7.0, 0.1),
        ];
        bins.fill(&g, pts.iter().copied());
        let cell = g.index(g.cell_of(Vec2::new(0.5, 0.5)));
        assert_eq!(bins.in_cell(cell).collect::<Vec<_>>(), vec![3, 2, 0]);
        // Filled again, a cell keeps only this tick's robots.
        bins.fill(&g, pts[1..2].iter().copied());
        assert_eq!(bins.in_cell(cell).count(), 0);
        let far = g.index(g.cell_of(Vec2::new(3.5, 3.5)));
        assert_eq!(bins.in_cell(far).collect::<Vec<_>>(), vec![0]);
        let n: Vec<usize> = g.neighbourhood(g.cell_of(Vec2::new(9.0, 9.0))).collect();
        assert_eq!(
            n.len(),
            4,
            "a point beyond the corner is in the corner cell: three neighbours and itself"
        );
    }
}
