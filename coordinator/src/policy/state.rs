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
            follower: vec![None; ctx.map.areas.len()],
            guests: Vec::new(),
            cov: Coverage::build(ctx.map, &ctx.table, &vec![0; n]),
            dirty: vec![true; n],
        };
        for i in 0..n {
            c.take(ctx, i, ctx.table.route(i)[0]);
        }
        c
    }

    /// The claim state with robot `i`'s route replaced by `route` (cut short, or restored
    /// whole): every robot keeps where it is and what it holds, except the part of `i`'s
    /// holding beyond `route`, which is given back. `route` must start like the old one up to
    /// where `i` is ([`Claims::restore`] refuses otherwise).
    pub fn with_route<'m>(
        &self,
        ctx: &Ctx<'m>,
        i: usize,
        route: &[AreaId],
    ) -> Result<(Ctx<'m>, Self), RestoreError> {
        let n = ctx.table.len();
        let last = route.len().saturating_sub(1);
        let k: Vec<usize> = (0..n).map(|j| self.k(j)).collect();
        let held: Vec<usize> = (0..n)
            .map(|j| match j == i {
                true => self.held_to(j).min(last),
                false => self.held_to(j),
            })
            .collect();
        let routes = (0..n)
            .map(|j| match j == i {
                true => route.to_vec(),
                false => ctx.table.route(j).to_vec(),
            })
            .collect();
        let cut = Ctx::new(ctx.map, routes, ctx.params);
        let restored = Self::restore(&cut, &k, &held)?;
        Ok((cut, restored))
    }

    /// Rebuilds the claim state from what every robot reports it is in (`k[i]`) and holds
    /// (`route[k[i]..=held_to[i]]`): how a restarted coordinator starts, before it grants
    /// anything. Refused, naming the robots and the area, when two reported holdings overlap
    /// (sub-/super-areas and single-robot zones included) — except where one robot follows
    /// another through an area, as the policy allows ([`Claims::safety_violation`]) — or a
    /// report does not fit its route.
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
            follower: vec![None; ctx.map.areas.len()],
            guests: Vec::new(),
            cov: Coverage::build(ctx.map, &ctx.table, k),
            dirty: vec![true; n],
        };
        for i in 0..n {
            for &a in &ctx.table.route(i)[k[i]..=held_to[i]] {
                if let Some(j) = ctx.map.exclusive_set(a).iter().find_map(|b| {
                    if ctx.capacity(b) > 1 {
                        return c.crowding(ctx, i, b);
                    }
                    let (o, f) = (c.owner[b.index()], c.follower[b.index()]);
                    // A third holder never fits; a second only as a follower (checked below).
                    f.or(o.filter(|_| !ctx.params.sharing))
                        .filter(|&o| o as usize != i)
                }) {
                    return Err(RestoreError::Overlap {
                        a: j as usize,
                        b: i,
                        area: ctx.map.area(a).name.clone(),
                    });
                }
                c.take(ctx, i, a);
            }
        }
        if let Some(v) = c.safety_violation(ctx) {
            return Err(RestoreError::Overlap {
                a: v.robots[0],
                b: v.robots[1],
                area: ctx.map.area(v.area).name.clone(),
            });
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

    /// The robots holding `area` itself or any area its holding excludes (at most two, a robot
    /// and the one following it, except in an area with room for more).
    pub fn holders(&self, ctx: &Ctx<'_>, area: AreaId) -> impl Iterator<Item = usize> {
        let mut out: Vec<usize> = ctx
            .map
            .exclusive_areas(area)
            .iter()
            .flat_map(|a| {
                [self.owner[a.index()], self.follower[a.index()]]
                    .into_iter()
                    .flatten()
                    .chain(self.guests_of(*a))
            })
            .map(|o| o as usize)
            .collect();
        out.sort_unstable();
        out.dedup();
        out.into_iter()
    }

    /// The robots holding area `a` as one of several it has room for.
    fn guests_of(&self, a: AreaId) -> impl Iterator<Item = u32> + '_ {
        self.guests
            .iter()
            .filter(move |&&(b, _)| b == a.0)
            .map(|&(_, r)| r)
    }

    /// Areas held by two or more robots at once: one following the other, or several in an
    /// area with room for them.
    pub fn shared_areas(&self) -> usize {
        let mut crowded: Vec<u32> = self
            .guests
            .iter()
            .map(|&(a, _)| a)
            .filter(|&a| self.guests_of(AreaId(a)).nth(1).is_some())
            .collect();
        crowded.sort_unstable();
        crowded.dedup();
        self.follower.iter().filter(|f| f.is_some()).count() + crowded.len()
    }

    /// The robots robot `j` holds an area with room for several together with: its controller
    /// keeps apart from each (whichever way they go), as they do from it.
    pub fn co_holders(&self, ctx: &Ctx<'_>, j: usize) -> Vec<usize> {
        let mut out: Vec<usize> = self
            .held(ctx, j)
            .iter()
            .filter(|a| ctx.capacity(**a) > 1)
            .flat_map(|a| self.guests_of(*a))
            .map(|g| g as usize)
            .filter(|&g| g != j)
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }

    #[inline]
    pub(super) fn take(&mut self, ctx: &Ctx<'_>, i: usize, area: AreaId) {
        let me = Some(i as u32);
        for a in ctx.map.exclusive_areas(area).iter().copied() {
            if ctx.capacity(a) > 1 {
                // Only ever an area with room left (`claimable`).
                if !self.guests.contains(&(a.0, i as u32)) {
                    self.guests.push((a.0, i as u32));
                }
                continue;
            }
            let (o, f) = (&mut self.owner[a.index()], &mut self.follower[a.index()]);
            if o.is_none() || *o == me {
                *o = me;
            } else {
                // Only ever a shared area the policy let `i` follow into (`can_follow`).
                *f = me;
            }
        }
    }

    /// Robot `i` gives `area` (and what its holding excludes) back; a robot following it
    /// there keeps holding it.
    #[inline]
    fn release(&mut self, ctx: &Ctx<'_>, i: usize, area: AreaId) {
        let me = Some(i as u32);
        for a in ctx.map.exclusive_areas(area).iter().copied() {
            if ctx.capacity(a) > 1 {
                self.guests.retain(|&g| g != (a.0, i as u32));
                continue;
            }
            let (o, f) = (&mut self.owner[a.index()], &mut self.follower[a.index()]);
            if *o == me {
                *o = f.take();
            } else if *f == me {
                *f = None;
            }
        }
    }

    #[inline]
    pub(super) fn claimable(&self, ctx: &Ctx<'_>, i: usize, area: AreaId) -> bool {
        ctx.map.exclusive_set(area).iter().all(|a| {
            if ctx.capacity(a) > 1 {
                return self.crowding(ctx, i, a).is_none();
            }
            self.owner[a.index()].is_none_or(|o| o as usize == i)
                && self.follower[a.index()].is_none_or(|o| o as usize == i)
        })
    }

    /// Whether robot `i` may take its route's area `t` now: it is free of others, or robot `i`
    /// may follow the one robot holding it ([`Claims::can_follow`]).
    #[inline]
    pub(super) fn claimable_at(&self, ctx: &Ctx<'_>, i: usize, t: usize) -> bool {
        self.claimable(ctx, i, ctx.table.route(i)[t]) || self.can_follow(ctx, i, t).is_some()
    }

    /// The robot that robot `j` may follow into its route's area `t`, if any. Same-direction
    /// following: the area allows it ([`claimnav_map::Area::follow`]: holding it excludes only
    /// itself), sharing is on, exactly one other robot `i` holds it, `i` is *in* it, already
    /// holds its next area (so it leaves the area forward and needs nothing more to do so), and
    /// came from the area `j` comes from and goes where `j` goes next (or `j` ends there). The
    /// follower's controller keeps behind the leader's disc; the follower cannot claim past the
    /// area before the leader has left it (the leader holds what comes next), so it never
    /// overtakes.
    pub fn can_follow(&self, ctx: &Ctx<'_>, j: usize, t: usize) -> Option<usize> {
        let route = ctx.table.route(j);
        let a = *route.get(t)?;
        if !ctx.params.sharing
            || ctx.params.variant != PolicyVariant::Claimnav
            || t == 0
            || t <= self.k[j]
            || !ctx.map.area(a).follow
            || self.follower[a.index()].is_some()
        {
            return None;
        }
        let i = self.owner[a.index()]? as usize;
        if i == j {
            return None;
        }
        self.leads(ctx, i, j, t).then_some(i)
    }

    /// Whether robot `i` is in its area `a` = `route_j[t]`, holds its next area, and passes `a`
    /// the way `j` does (see [`Claims::can_follow`]).
    fn leads(&self, ctx: &Ctx<'_>, i: usize, j: usize, t: usize) -> bool {
        claimnav_map::follow::leads(
            ctx.map,
            ctx.table.route(i),
            self.k[i],
            self.held_to[i],
            ctx.table.route(j),
            t,
        )
    }

    /// In area `a` with room for several ([`Ctx::capacity`]), a holder that keeps robot `i`
    /// out: one it would pass head-on, or any when there is no room left. `None` when `i` fits
    /// (or holds it already).
    fn crowding(&self, ctx: &Ctx<'_>, i: usize, a: AreaId) -> Option<u32> {
        if self.guests_of(a).any(|g| g as usize == i) {
            return None;
        }
        let head_on = self
            .guests_of(a)
            .find(|&g| self.head_on(ctx, i, g as usize, a));
        let full = self.guests_of(a).count() >= ctx.capacity(a) as usize;
        head_on.or_else(|| self.guests_of(a).next().filter(|_| full))
    }

    /// Whether robots `i` and `j` pass area `a` (next in `i`'s run from where it is, held by
    /// `j`) head-on: one leaves it into the area the other comes from. Robots that hold an area
    /// with room for several together never do: they come in one way or merge, and never have
    /// to pass each other face to face (nor at its door, one coming in as the other goes out).
    fn head_on(&self, ctx: &Ctx<'_>, i: usize, j: usize, a: AreaId) -> bool {
        let (ri, rj) = (ctx.table.route(i), ctx.table.route(j));
        let (Some(ti), Some(tj)) = (
            (self.k[i]..ri.len()).find(|&t| ri[t] == a),
            (self.k[j]..=self.held_to[j]).find(|&t| rj[t] == a),
        ) else {
            return false;
        };
        claimnav_map::follow::head_on(ri, ti, rj, tj)
    }

    /// Whether robot `i` holds robot `j`'s route area `t` and passes it the way `j` would: from
    /// the same area, to the same area (or `j` ends there). The wait same-direction following
    /// could remove.
    pub fn holds_same_way(&self, ctx: &Ctx<'_>, i: usize, j: usize, t: usize) -> bool {
        let (ri, rj) = (ctx.table.route(i), ctx.table.route(j));
        (self.k[i]..=self.held_to[i]).any(|q| claimnav_map::follow::same_way(ri, q, rj, t))
    }

    /// The robots robot `j` follows: those it shares an area of its holding with, which are
    /// ahead of it there (by the rule, not by which slot holds whom: a restored state fills
    /// the slots in robot order). Its controller keeps behind their discs.
    pub fn leaders(&self, ctx: &Ctx<'_>, j: usize) -> Vec<usize> {
        let route = ctx.table.route(j);
        let mut out: Vec<usize> = (self.k[j]..=self.held_to[j])
            .flat_map(|t| {
                let a = route[t].index();
                [self.owner[a], self.follower[a]]
                    .into_iter()
                    .flatten()
                    .map(|o| o as usize)
                    .filter(move |&o| o != j && self.leads(ctx, o, j, t))
            })
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }

    #[inline]
    pub(super) fn grant(&mut self, ctx: &Ctx<'_>, i: usize, to: usize, report: &mut UpdateReport) {
        for t in self.held_to[i] + 1..=to {
            self.take(ctx, i, ctx.table.route(i)[t]);
        }
        if to > self.held_to[i]
            && ctx.params.sharing
            && ctx.params.variant == PolicyVariant::Claimnav
        {
            // Robot `i` now holds its next area: robots behind it may follow it into the one it
            // is in (if it entered it: a start area has no way in to share).
            let here = ctx.table.route(i)[self.k[i]];
            if self.k[i] >= 1 && ctx.map.area(here).follow {
                for &j in ctx.table.touching(here) {
                    if j as usize != i {
                        self.dirty[j as usize] = true;
                    }
                }
            }
        }
        report.areas_granted += to.saturating_sub(self.held_to[i]);
        self.held_to[i] = self.held_to[i].max(to);
    }

    /// Gives back everything but the current area (the paper's from-scratch rebuild).
    pub(super) fn reset_to_current(&mut self, ctx: &Ctx<'_>, i: usize) {
        for t in self.k[i] + 1..=self.held_to[i] {
            self.release(ctx, i, ctx.table.route(i)[t]);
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
        self.release(ctx, i, left);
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

    /// Two robots and an area they may not both hold, if any: an independent check of
    /// requirement 1 over all pairs, for tests, the verifier and a restarted coordinator (the
    /// policy itself never grants such a claim). Two robots may both hold an area (counting
    /// sub-/super-areas and single-robot zones) only when it is one area in both their runs,
    /// it allows following, sharing is on, and one of them is in it, holds past it and passes
    /// it the way the other does (same area before, same area after): never head-on, never
    /// more than two, and the one behind cannot claim past the one ahead. An area with room
    /// for `k` robots ([`Ctx::capacity`]) may be held by any `k` of which none leaves it into
    /// the area another comes from.
    pub fn safety_violation(&self, ctx: &Ctx<'_>) -> Option<SafetyViolation> {
        let n = self.n_robots();
        let sets: Vec<claimnav_map::AreaSet> = (0..n).map(|i| self.held_set(ctx, i)).collect();
        let index_of = |i: usize, a: AreaId| {
            (self.k[i]..=self.held_to[i]).find(|&t| ctx.table.route(i)[t] == a)
        };
        let mut holders = vec![0u8; ctx.map.areas.len()];
        for set in &sets {
            for a in set.iter() {
                holders[a.index()] = holders[a.index()].saturating_add(1);
            }
        }
        for i in 0..n {
            for j in i + 1..n {
                for a in sets[i].intersection(&sets[j]).iter() {
                    let room = ctx.capacity(a);
                    let why = if room > 1 {
                        // Any of them, coming in one way or merging: the controllers keep them
                        // apart, and none has to pass another face to face.
                        if u32::from(holders[a.index()]) > room {
                            Some("more robots hold it than it has room for")
                        } else {
                            self.head_on(ctx, i, j, a).then_some(
                                "they pass it head-on, one leaving it where the other comes from",
                            )
                        }
                    } else if holders[a.index()] > 2 {
                        Some("more than two robots hold it")
                    } else if !(ctx.params.sharing
                        && ctx.params.variant == PolicyVariant::Claimnav
                        && ctx.map.area(a).follow)
                    {
                        Some("it is not shared")
                    } else {
                        match (index_of(i, a), index_of(j, a)) {
                            (Some(ti), Some(tj))
                                if self.leads(ctx, i, j, tj) || self.leads(ctx, j, i, ti) =>
                            {
                                None
                            }
                            (Some(_), Some(_)) => {
                                Some("neither is ahead in it, passing it the other's way")
                            }
                            _ => Some("it is not in both runs"),
                        }
                    };
                    if let Some(why) = why {
                        return Some(SafetyViolation {
                            robots: [i, j],
                            area: a,
                            why,
                        });
                    }
                }
            }
        }
        None
    }
}
