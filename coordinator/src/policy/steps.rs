//! Algorithm 1's steps 2 and 3 as claimnav runs them: through to `k_free` or a guarded partial
//! claim, then non-conflict areas ahead up to `N_ch`.

#[allow(clippy::wildcard_imports)]
use super::*;

/// Claimnav step 2: through to `k_free` if claimable, else a guarded partial claim.
pub(super) fn claim_conflict_areas(
    eval: &Eval<'_, '_>,
    c: &mut Claims,
    i: usize,
    report: &mut UpdateReport,
) {
    let ctx = eval.ctx;
    if c.is_done(ctx, i) {
        return;
    }
    let scope = Scope::All;
    let e = c.held_to[i];
    if let Some(lead) = ctx.params.claim_lead
        && e - c.k[i] > lead
    {
        return; // claims contested areas once it is close to the end of what it holds
    }
    let k_free = eval.k_free(c, &scope, i, true);
    if k_free.is_some_and(|kf| e >= kf) {
        return; // already holds through a free waiting place
    }
    let k_claim = eval.k_claim(c, i);
    let through = k_free.filter(|&kf| k_claim >= kf);
    let upper = k_free.map_or(k_claim, |kf| k_claim.min(kf - 1));
    let filters = ctx.params.trap_filters;
    let t_start = if filters {
        eval.t_start(c, &scope, i)
    } else {
        usize::MAX
    };
    let route = ctx.table.route(i);
    let candidate = |c: &Claims, kappa: usize| {
        kappa < t_start
            && ctx.map.area(route[kappa]).wait_allowed
            && (!filters || eval.head_on_ok(c, i, kappa))
    };
    let partial_ok = |c: &Claims, kappa: usize, report: &mut UpdateReport| {
        candidate(c, kappa) && eval.schedule_ok(c, i, kappa, false, report)
    };
    if ctx.params.short_claims {
        // The nearest place to wait that keeps a schedule, so that what the robot holds ahead
        // of it blocks as few others as it can; the through-claim only when there is none.
        // Without the filters only the nearest place to wait is searched: one schedule search
        // per robot evaluated, so that an update's cost stays near-linear in the fleet.
        for kappa in e + 1..=upper {
            if !candidate(c, kappa) {
                continue;
            }
            if eval.schedule_ok(c, i, kappa, false, report) {
                c.grant(ctx, i, kappa, report);
                return;
            }
            if !filters {
                break;
            }
        }
        if let Some(kf) = through {
            c.grant(ctx, i, kf, report);
        }
        return;
    }
    if let Some(kf) = through {
        c.grant(ctx, i, kf, report);
        return;
    }
    for kappa in (e + 1..=upper).rev() {
        if partial_ok(c, kappa, report) {
            c.grant(ctx, i, kappa, report);
            return;
        }
    }
}

/// Step 3: claim contiguous non-conflict areas ahead, up to `k_t + N_ch`.
pub(super) fn claim_nconf(
    eval: &Eval<'_, '_>,
    c: &mut Claims,
    scope: &Scope<'_>,
    i: usize,
    report: &mut UpdateReport,
) {
    let ctx = eval.ctx;
    let route = ctx.table.route(i);
    let bound = (c.k[i] + ctx.params.n_ch).min(route.len() - 1);
    let mut t = c.held_to[i];
    while t < bound && !eval.meets(c, scope, i, route[t + 1]) {
        // The printed k_nconf does not test claimability; with N_ch ≤ N_h a non-conflict area of a
        // group cannot be held outside it. The claimnav variant also checks, at no cost.
        if ctx.params.variant == PolicyVariant::Claimnav && !c.claimable(ctx, i, route[t + 1]) {
            break;
        }
        t += 1;
    }
    if t > c.held_to[i] {
        c.grant(ctx, i, t, report);
    }
}
