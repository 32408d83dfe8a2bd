//! The QP's layout: where each robot's states, inputs and slacks sit among the variables,
//! the rows of its constraints, and the fixed sparsity pattern that lets one solver be updated
//! in place.

#[allow(clippy::wildcard_imports)]
use super::*;

pub(super) const NX: usize = 4;
pub(super) const NU: usize = 2;

/// Variable and row layout of a QP over `robots` robots: one block per robot (states, inputs,
/// slacks), then the robot–robot rows. A single robot is the one-block case.
#[derive(Debug, Clone, Copy)]
pub(super) struct Layout {
    pub(super) n: usize,
    pub(super) m: usize,
    pub(super) robots: usize,
    /// Stages `1..=hard` carry the hard radius (and the soft one); later stages only the soft
    /// one: with the stage's slack on both, `r_soft > r_hard` makes the hard row redundant.
    pub(super) hard: usize,
}

impl Layout {
    pub(super) fn block(&self) -> usize {
        NX * (self.n + 1) + NU * self.n + self.n
    }
    pub(super) fn x(&self, r: usize, k: usize, i: usize) -> usize {
        r * self.block() + NX * k + i
    }
    pub(super) fn u(&self, r: usize, k: usize, j: usize) -> usize {
        r * self.block() + NX * (self.n + 1) + NU * k + j
    }
    /// Slack of stage `k` in `1..=n`.
    pub(super) fn s(&self, r: usize, k: usize) -> usize {
        r * self.block() + NX * (self.n + 1) + NU * self.n + k - 1
    }
    pub(super) fn n_vars(&self) -> usize {
        self.robots * self.block()
    }
    pub(super) fn n_eq(&self) -> usize {
        NX * (self.n + 1)
    }
    /// Inequality rows of one robot's block: speed, input and slack bounds, walls.
    pub(super) fn n_ineq(&self) -> usize {
        2 * self.n + 4 * self.n + self.n + self.m * (self.hard + self.n)
    }
    pub(super) fn n_pairs(&self) -> usize {
        self.robots * self.robots.saturating_sub(1) / 2
    }
    /// Per robot its dynamics (zero cone) then its inequalities; the pair rows last.
    pub(super) fn cones(&self) -> Vec<SupportedConeT<f64>> {
        let mut cones = Vec::with_capacity(2 * self.robots + 1);
        for _ in 0..self.robots {
            cones.push(SupportedConeT::ZeroConeT(self.n_eq()));
            cones.push(SupportedConeT::NonnegativeConeT(self.n_ineq()));
        }
        if self.n_pairs() > 0 {
            cones.push(SupportedConeT::NonnegativeConeT(
                (self.hard + self.n) * self.n_pairs(),
            ));
        }
        cones
    }
}

/// Triplets in a fixed order; converted to CSC once, values re-permuted on every update.
pub(super) struct Pattern {
    pub(super) perm: Vec<usize>,
    pub(super) colptr: Vec<usize>,
    pub(super) rowval: Vec<usize>,
}

impl Pattern {
    pub(super) fn new(n_cols: usize, trip: &[(usize, usize, f64)]) -> Self {
        let mut perm: Vec<usize> = (0..trip.len()).collect();
        perm.sort_by_key(|&t| (trip[t].1, trip[t].0));
        let mut colptr = vec![0usize; n_cols + 1];
        for &(_, c, _) in trip {
            colptr[c + 1] += 1;
        }
        for c in 0..n_cols {
            colptr[c + 1] += colptr[c];
        }
        let rowval = perm.iter().map(|&t| trip[t].0).collect();
        Self {
            perm,
            colptr,
            rowval,
        }
    }
    pub(super) fn values(&self, trip: &[(usize, usize, f64)]) -> Vec<f64> {
        self.perm.iter().map(|&t| trip[t].2).collect()
    }
    pub(super) fn matrix(&self, n_rows: usize, trip: &[(usize, usize, f64)]) -> CscMatrix<f64> {
        CscMatrix::new(
            n_rows,
            self.colptr.len() - 1,
            self.colptr.clone(),
            self.rowval.clone(),
            self.values(trip),
        )
    }
}

pub(super) struct Problem {
    pub(super) a_trip: Vec<(usize, usize, f64)>,
    pub(super) b: Vec<f64>,
    pub(super) q: Vec<f64>,
}
