//! Coordinating groups (paper, "Coordinating agent selection").

#[allow(clippy::wildcard_imports)]
use super::*;

/// Coordinating groups (paper, "Coordinating agent selection"): horizon
/// `vp(p_i[k_t..=k_h])` with `k_h = max(k_free, k_t + N_h)` (clamped to the route), robots
/// paired when horizons overlap, groups the connected components. Sorted by smallest member.
pub fn groups(ctx: &Ctx<'_>, c: &Claims) -> Vec<Vec<usize>> {
    let n = c.n_robots();
    let eval = Eval { ctx };
    let mut uf: Vec<usize> = (0..n).collect();
    fn find(uf: &mut [usize], mut x: usize) -> usize {
        while uf[x] != x {
            uf[x] = uf[uf[x]];
            x = uf[x];
        }
        x
    }
    let mut first_at: Vec<Option<usize>> = vec![None; ctx.map.areas.len()];
    for i in 0..n {
        let last = ctx.table.last(i);
        let kf = eval.k_free(c, &Scope::All, i, false).unwrap_or(last);
        let kh = kf.max(c.k[i] + ctx.params.n_h).min(last);
        for &a in &ctx.table.route(i)[c.k[i]..=kh] {
            for b in ctx.map.exclusive_areas(a).iter().copied() {
                match first_at[b.index()] {
                    None => first_at[b.index()] = Some(i),
                    Some(j) => {
                        let (ri, rj) = (find(&mut uf, i), find(&mut uf, j));
                        if ri != rj {
                            uf[ri.max(rj)] = ri.min(rj);
                        }
                    }
                }
            }
        }
    }
    let mut by_root: Vec<Vec<usize>> = vec![Vec::new(); n];
    for i in 0..n {
        let r = find(&mut uf, i);
        by_root[r].push(i);
    }
    by_root.into_iter().filter(|g| !g.is_empty()).collect()
}

/// The coordinating groups of robots standing at route indices `positions`, without claims:
/// the grouping the `joint` baseline (one MPC per group) uses, where robots move by their own
/// plan and the area index just follows each robot.
pub fn groups_at(ctx: &Ctx<'_>, positions: &[usize]) -> Vec<Vec<usize>> {
    let k: Vec<usize> = positions
        .iter()
        .enumerate()
        .map(|(i, &k)| k.min(ctx.table.last(i)))
        .collect();
    let c = Claims {
        cov: Coverage::build(ctx.map, &ctx.table, &k),
        held_to: k.clone(),
        owner: vec![None; ctx.map.areas.len()],
        follower: vec![None; ctx.map.areas.len()],
        guests: Vec::new(),
        dirty: vec![false; k.len()],
        k,
    };
    groups(ctx, &c)
}
