//! The paper's indices, evaluated for one robot: `C_ij` as "meets another robot's remaining
//! route", `k_free`, `k_claim`, `T`, `k_nblock` (the module docs of [`super`] give our reading
//! of each).

#[allow(clippy::wildcard_imports)]
use super::*;

/// Which robots count when asking "does this area meet another robot's remaining route?".
pub(super) enum Scope<'g> {
    All,
    Group(&'g [usize]),
}

pub(super) struct Eval<'a, 'm> {
    pub(super) ctx: &'a Ctx<'m>,
}

impl Eval<'_, '_> {
    #[inline]
    pub(super) fn meets(&self, c: &Claims, scope: &Scope<'_>, i: usize, area: AreaId) -> bool {
        let ctx = self.ctx;
        match scope {
            Scope::All => c.cov.meets_others(ctx.map, &ctx.table, i, c.k[i], area),
            Scope::Group(g) => g.iter().any(|&j| {
                j != i
                    && ctx
                        .table
                        .remaining(j, c.k[j])
                        .is_some_and(|r| r.intersects(ctx.map.exclusive_set(area)))
            }),
        }
    }

    /// `k_free`, or `None` when no later area is a free waiting place.
    #[inline]
    pub(super) fn k_free(
        &self,
        c: &Claims,
        scope: &Scope<'_>,
        i: usize,
        need_wait: bool,
    ) -> Option<usize> {
        let route = self.ctx.table.route(i);
        (c.k[i] + 1..route.len()).find(|&t| {
            (!need_wait || self.ctx.map.area(route[t]).wait_allowed)
                && !self.meets(c, scope, i, route[t])
        })
    }

    /// `k_claim`: the largest index such that everything from `k_t` to it is claimable.
    #[inline]
    pub(super) fn k_claim(&self, c: &Claims, i: usize) -> usize {
        let route = self.ctx.table.route(i);
        let mut t = c.k[i];
        while t < route.len() - 1 && c.claimable_at(self.ctx, i, t + 1) {
            t += 1;
        }
        t
    }

    /// First index of `T` (the in-conflict approach to the goal), or `route.len()` when empty.
    #[inline]
    pub(super) fn t_start(&self, c: &Claims, scope: &Scope<'_>, i: usize) -> usize {
        let route = self.ctx.table.route(i);
        let mut s = route.len();
        while s > c.k[i] + 1 && self.meets(c, scope, i, route[s - 1]) {
            s -= 1;
        }
        s
    }

    /// The head-on test of `k_nblock` for waiting at index `kappa`: no other robot `j` enters
    /// `barvp(p_i[κ])` at an index `q > k_j` coming from an area that meets `p_i[κ+1]`.
    #[inline]
    pub(super) fn head_on_ok(&self, c: &Claims, i: usize, kappa: usize) -> bool {
        let (map, table) = (self.ctx.map, &self.ctx.table);
        let route = table.route(i);
        let Some(&next) = route.get(kappa + 1) else {
            return true;
        };
        let next_ex = map.exclusive_set(next);
        map.barvp(route[kappa]).iter().all(|w| {
            table.visits(w).iter().all(|&(j, q)| {
                let (j, q) = (j as usize, q as usize);
                j == i
                    || q <= c.k[j]
                    || !next_ex.intersects(map.exclusive_set(table.route(j)[q - 1]))
            })
        })
    }

    /// Whether a schedule still exists once robot `i` holds up to `kappa` (and everyone has
    /// reached the end of their claims), within the full budget (`full`: the progress
    /// fallback's and a long-waiting robot's search) or the partial claims' small one. Only a
    /// full search that runs out counts as undecided: a partial claim not shown safe in time
    /// is an optional one not made.
    pub(super) fn schedule_ok(
        &self,
        c: &Claims,
        i: usize,
        kappa: usize,
        full: bool,
        report: &mut UpdateReport,
    ) -> bool {
        report.schedule_checks += 1;
        let mut proj = c.held_to.clone();
        proj[i] = kappa;
        let params = &self.ctx.params;
        let budget_states = if full {
            params.budget_states
        } else {
            params.partial_budget_states
        };
        let answer =
            feasibility::schedule_exists(self.ctx.map, &self.ctx.table, &proj, budget_states);
        if answer == Feasibility::Unknown && full {
            report.undecided_checks += 1;
        }
        answer == Feasibility::Feasible
    }
}
