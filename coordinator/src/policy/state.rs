//! The claim state and the moves on it: a fresh start, a restore from what robots report,
//! a crossing (which releases the area left), the grants the policy makes, and the
//! independent safety check.

#[allow(clippy::wildcard_imports)]
use super::*;

impl Claims {
    /// Every robot at the start of its route, holding only its start area. Start areas must be
    /// pairwise non-conflicting (the feasibility check guarantees it).
    pub fn new(ctx: &Ctx<'_>) -> Self {
        let n = ctx.table.len();
        let mut c = Self {
            k: vec![0; n],
            held_to: vec![0; n],
            owner: vec![None; ctx.map.areas.len()],
            cov: Coverage::build(ctx.map, &ctx.table, &vec![0; n]),
            dirty: vec![true; n],
        };
        for i in 0..n {
            c.take(ctx, i, ctx.table.route(i)[0]);
        }
        c
    }

    /// Rebuilds the claim state from what every robot reports it is in (`k[i]`) and holds
    /// (`route[k[i]..=held_to[i]]`): how a restarted coordinator starts, before it grants
    /// anything. Refused, naming the robots and the area, when two reported holdings overlap
    /// (sub-/super-areas and single-robot zones included) or a report does not fit its route.
    pub fn restore(ctx: &Ctx<'_>, k: &[usize], held_to: &[usize]) -> Result<Self, RestoreError> {
        let n = ctx.table.len();
        if k.len() != n || held_to.len() != n {
            return Err(RestoreError::Count {
                expected: n,
                got: k.len().min(held_to.len()),
            });
        }
        for i in 0..n {
            if k[i] > held_to[i] || held_to[i] > ctx.table.last(i) {
                return Err(RestoreError::OffRoute {
                    robot: i,
                    k: k[i],
                    held_to: held_to[i],
                });
            }
        }
        let mut c = Self {
            k: k.to_vec(),
            held_to: held_to.to_vec(),
            owner: vec![None; ctx.map.areas.len()],
            cov: Coverage::build(ctx.map, &ctx.table, k),
            dirty: vec![true; n],
        };
        for i in 0..n {
            for &a in &ctx.table.route(i)[k[i]..=held_to[i]] {
                if let Some(j) = ctx
                    .map
                    .exclusive_set(a)
                    .iter()
                    .find_map(|b| c.owner[b.index()].filter(|&o| o as usize != i))
                {
                    return Err(RestoreError::Overlap {
                        a: j as usize,
                        b: i,
                        area: ctx.map.area(a).name.clone(),
                    });
                }
                c.take(ctx, i, a);
            }
        }
        Ok(c)
    }

    #[inline]
    pub fn k(&self, i: usize) -> usize {
        self.k[i]
    }

    #[inline]
    pub fn held_to(&self, i: usize) -> usize {
        self.held_to[i]
    }

    #[inline]
    pub fn n_robots(&self) -> usize {
        self.k.len()
    }

    /// Areas held by robot `i` (paper `R_i`, before widening), in route order.
    pub fn held<'a>(&self, ctx: &'a Ctx<'_>, i: usize) -> &'a [AreaId] {
        &ctx.table.route(i)[self.k[i]..=self.held_to[i]]
    }

    /// What robot `i` excludes the others from now: the exclusive sets of what it holds.
    pub fn held_set(&self, ctx: &Ctx<'_>, i: usize) -> claimnav_map::AreaSet {
        ctx.map.exclusive_union(self.held(ctx, i))
    }

    #[inline]
    pub fn is_done(&self, ctx: &Ctx<'_>, i: usize) -> bool {
        self.k[i] == ctx.table.last(i)
    }

    pub fn all_done(&self, ctx: &Ctx<'_>) -> bool {
        (0..self.n_robots()).all(|i| self.is_done(ctx, i))
    }

    /// Whether robot `i` may cross into its next area now.
    #[inline]
    pub fn can_move(&self, i: usize) -> bool {
        self.held_to[i] > self.k[i]
    }

    /// A compact key of the state (positions and holdings).
    pub fn key(&self) -> Vec<(u32, u32)> {
        self.k
            .iter()
            .zip(&self.held_to)
            .map(|(&k, &h)| (k as u32, h as u32))
            .collect()
    }

    #[inline]
    pub(super) fn take(&mut self, ctx: &Ctx<'_>, i: usize, area: AreaId) {
        for a in ctx.map.exclusive_areas(area).iter().copied() {
            self.owner[a.index()] = Some(i as u32);
        }
    }

    #[inline]
    pub(super) fn claimable(&self, ctx: &Ctx<'_>, i: usize, area: AreaId) -> bool {
        ctx.map
            .exclusive_set(area)
            .iter()
            .all(|a| self.owner[a.index()].is_none_or(|o| o as usize == i))
    }

    #[inline]
    pub(super) fn grant(&mut self, ctx: &Ctx<'_>, i: usize, to: usize, report: &mut UpdateReport) {
        for t in self.held_to[i] + 1..=to {
            self.take(ctx, i, ctx.table.route(i)[t]);
        }
        report.areas_granted += to.saturating_sub(self.held_to[i]);
        self.held_to[i] = self.held_to[i].max(to);
    }

    /// Gives back everything but the current area (the paper's from-scratch rebuild).
    pub(super) fn reset_to_current(&mut self, ctx: &Ctx<'_>, i: usize) {
        for t in self.k[i] + 1..=self.held_to[i] {
            for a in ctx
                .map
                .exclusive_areas(ctx.table.route(i)[t])
                .iter()
                .copied()
            {
                self.owner[a.index()] = None;
            }
        }
        self.held_to[i] = self.k[i];
        self.take(ctx, i, ctx.table.route(i)[self.k[i]]);
    }

    /// Robot `i` crosses the interface into its next area, releasing the area it leaves.
    pub fn cross(&mut self, ctx: &Ctx<'_>, i: usize) -> Result<(), CrossError> {
        if i >= self.n_robots() {
            return Err(CrossError::UnknownRobot(i));
        }
        if self.is_done(ctx, i) {
            return Err(CrossError::AtGoal(i));
        }
        if !self.can_move(i) {
            return Err(CrossError::NotHeld(i));
        }
        let route = ctx.table.route(i);
        let left = route[self.k[i]];
        self.cov.advance(&ctx.table, i, self.k[i], self.k[i] + 1);
        self.k[i] += 1;
        for a in ctx.map.exclusive_areas(left).iter().copied() {
            self.owner[a.index()] = None;
        }
        // Re-assert what is still held (an exclusive set shared with a held area stays held).
        for &a in &route[self.k[i]..=self.held_to[i]] {
            self.take(ctx, i, a);
        }
        self.dirty[i] = true;
        for b in ctx.map.exclusive_areas(left).iter().copied() {
            for &j in ctx.table.touching(b) {
                self.dirty[j as usize] = true;
            }
        }
        Ok(())
    }

    /// Two robots and an area they both hold (counting sub-/super-areas and single-robot zones),
    /// if any: an independent check of requirement 1 over all pairs, for tests and the verifier
    /// (the policy itself never grants such a claim).
    pub fn safety_violation(&self, ctx: &Ctx<'_>) -> Option<(usize, usize, AreaId)> {
        let n = self.n_robots();
        let sets: Vec<claimnav_map::AreaSet> = (0..n).map(|i| self.held_set(ctx, i)).collect();
        for i in 0..n {
            for j in i + 1..n {
                if let Some(a) = sets[i].intersection(&sets[j]).iter().next() {
                    return Some((i, j, a));
                }
            }
        }
        None
    }
}
