//! Algorithm 1's step 2 as printed in the paper (our reading), kept for comparison:
//! `claimnav verify --policy paper` shows where it deadlocks.

#[allow(clippy::wildcard_imports)]
use super::*;

/// Algorithm 1 lines 9–18 as printed (our reading), for comparison.
pub(super) fn paper_claim_conflict_areas(
    eval: &Eval<'_, '_>,
    c: &mut Claims,
    scope: &Scope<'_>,
    i: usize,
    report: &mut UpdateReport,
) {
    let ctx = eval.ctx;
    if c.is_done(ctx, i) {
        return;
    }
    let last = ctx.table.last(i);
    let k_free = eval.k_free(c, scope, i, false).unwrap_or(last + 1); // past the end
    let k_claim = eval.k_claim(c, i);
    if k_claim >= k_free {
        c.grant(ctx, i, k_free.min(last), report);
        return;
    }
    let t_start = eval.t_start(c, scope, i);
    let upper = k_claim.min(k_free);
    if let Some(kappa) = (c.k[i] + 1..=upper)
        .rev()
        .find(|&kappa| kappa < t_start && eval.head_on_ok(c, i, kappa))
    {
        c.grant(ctx, i, kappa, report);
    }
}
