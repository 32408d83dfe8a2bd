//! Synthetic maps for property tests and benchmarks: square cells on a grid, joined by an
//! interface wherever two kept cells touch. Built as map-file text and loaded through the normal
//! loader, so every synthetic map passes the same validation as a hand-written one.

use std::fmt::Write as _;

use crate::SemanticMap;

/// Cell edge length, metres.
pub const CELL_M: f64 = 1.0;

/// A `cols × rows` grid; `keep(c, r)` says whether a cell exists, `station(c, r)` whether it is
/// a station. Every two touching kept cells are joined. Returns `None` when the kept cells are
/// not connected (the loader rejects that).
pub fn grid(
    cols: usize,
    rows: usize,
    keep: impl Fn(usize, usize) -> bool,
    station: impl Fn(usize, usize) -> bool,
) -> Option<SemanticMap> {
    grid_joined(cols, rows, keep, station, |_, _| true)
}

/// Like [`grid`], but two touching kept cells are joined only where `joined((c, r), (c2, r2))`
/// (called with the west or south cell first).
pub fn grid_joined(
    cols: usize,
    rows: usize,
    keep: impl Fn(usize, usize) -> bool,
    station: impl Fn(usize, usize) -> bool,
    joined: impl Fn((usize, usize), (usize, usize)) -> bool,
) -> Option<SemanticMap> {
    let mut t = String::from("name = \"grid\"\n");
    let kept = |c: usize, r: usize| c < cols && r < rows && keep(c, r);
    for r in 0..rows {
        for c in 0..cols {
            if !kept(c, r) {
                continue;
            }
            let (x0, y0) = (c as f64 * CELL_M, r as f64 * CELL_M);
            let (x1, y1) = (x0 + CELL_M, y0 + CELL_M);
            let _ = writeln!(
                t,
                "[[area]]\nid = \"c{c}_{r}\"\npolygon = [[{x0}, {y0}], [{x1}, {y0}], [{x1}, {y1}], [{x0}, {y1}]]"
            );
            if station(c, r) {
                t.push_str("station = true\n");
            }
        }
    }
    for r in 0..rows {
        for c in 0..cols {
            if !kept(c, r) {
                continue;
            }
            let (x1, y1) = ((c + 1) as f64 * CELL_M, (r + 1) as f64 * CELL_M);
            let (x0, y0) = (c as f64 * CELL_M, r as f64 * CELL_M);
            if kept(c + 1, r) && joined((c, r), (c + 1, r)) {
                let _ = writeln!(
                    t,
                    "[[interface]]\nid = \"i{c}_{r}e\"\nareas = [\"c{c}_{r}\", \"c{}_{r}\"]\nsegment = [[{x1}, {y0}], [{x1}, {y1}]]",
                    c + 1
                );
            }
            if kept(c, r + 1) && joined((c, r), (c, r + 1)) {
                let _ = writeln!(
                    t,
                    "[[interface]]\nid = \"i{c}_{r}n\"\nareas = [\"c{c}_{r}\", \"c{c}_{}\"]\nsegment = [[{x0}, {y1}], [{x1}, {y1}]]",
                    r + 1
                );
            }
        }
    }
    SemanticMap::from_toml_str(&t, "grid").ok()
}

/// A warehouse-like grid for scale benchmarks: every third column and every third row is a
/// corridor; between them lie 2×2 blocks of storage cells, every storage cell a station and a
/// dead end joined only to the vertical corridor beside it.
pub fn warehouse(cols: usize, rows: usize) -> Option<SemanticMap> {
    let corridor = |c: usize, r: usize| c.is_multiple_of(3) || r.is_multiple_of(3);
    grid_joined(
        cols,
        rows,
        |_, _| true,
        move |c, r| !corridor(c, r),
        move |a, b| {
            let (ca, cb) = (corridor(a.0, a.1), corridor(b.0, b.1));
            // Corridor–corridor, or a storage cell and the corridor cell west/east of it.
            (ca && cb) || (ca != cb && a.1 == b.1)
        },
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn grid_maps_load_and_have_the_expected_cells() {
        let m = super::grid(3, 2, |c, r| !(c == 1 && r == 1), |c, _| c == 0).unwrap();
        assert_eq!(m.areas.len(), 5);
        assert_eq!(m.interfaces.len(), 4);
        assert_eq!(m.stations().len(), 2);
        assert!(
            super::grid(3, 1, |c, _| c != 1, |_, _| false).is_none(),
            "disconnected grid must be rejected"
        );
        let w = super::warehouse(10, 10).unwrap();
        assert!(w.stations().len() > 30);
    }
}
