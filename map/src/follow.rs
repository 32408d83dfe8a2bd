//! Same-direction following: when one robot may hold an area another holds, one rule for the
//! claim policy, its independent safety check and the network's safety monitor.

use crate::{AreaId, SemanticMap};

/// Whether a robot on route `lead`, in `lead[k]` and holding up to `lead[held_to]`, leads a
/// robot on route `follow` through `follow[t]`, so that both may hold that area: the area
/// allows following ([`crate::Area::follow`]), the leader is in it and already holds its next
/// area (it leaves forward and needs nothing more to do so), and both come from the same area
/// and go to the same area (or the follower ends its route there). Never head-on, and the
/// follower, which cannot claim past the area before the leader has left it, never overtakes.
pub fn leads(
    map: &SemanticMap,
    lead: &[AreaId],
    k: usize,
    held_to: usize,
    follow: &[AreaId],
    t: usize,
) -> bool {
    let (Some(&here), Some(&area)) = (lead.get(k), follow.get(t)) else {
        return false;
    };
    here == area
        && map.area(area).follow
        && held_to > k
        && held_to < lead.len()
        && same_way(lead, k, follow, t)
}

/// Whether route `a` through its area `a[q]` and route `b` through `b[t]` pass it head-on: one
/// goes on into the area the other comes from.
pub fn head_on(a: &[AreaId], q: usize, b: &[AreaId], t: usize) -> bool {
    let before = |r: &[AreaId], i: usize| i.checked_sub(1).map(|p| r[p]);
    let after = |r: &[AreaId], i: usize| r.get(i + 1).copied();
    let meets = |x: Option<AreaId>, y: Option<AreaId>| x.is_some() && x == y;
    meets(after(a, q), before(b, t)) || meets(before(a, q), after(b, t))
}

/// Whether route `a` passes its area `a[q]` the way route `b` passes `b[t]`: the same area, from
/// the same area, to the same area (or `b` ends there).
pub fn same_way(a: &[AreaId], q: usize, b: &[AreaId], t: usize) -> bool {
    q >= 1
        && t >= 1
        && a.get(q).is_some_and(|x| b.get(t) == Some(x))
        && a[q - 1] == b[t - 1]
        && (t + 1 == b.len() || a.get(q + 1) == b.get(t + 1))
}
