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
    k >= 1
        && t >= 1
        && here == area
        && map.area(area).follow
        && held_to > k
        && held_to < lead.len()
        && lead[k - 1] == follow[t - 1]
        && (t + 1 == follow.len() || lead.get(k + 1) == follow.get(t + 1))
}
