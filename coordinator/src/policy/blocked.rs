//! Which robots can still finish while some robots stay where they are (a gone agent's
//! robot holds what it holds): [`Claims::blocked_by`].

#[allow(clippy::wildcard_imports)]
use super::*;

impl Claims {
    /// Which robots cannot finish while the robots in `stuck` stay where they are (a robot whose
    /// agent is gone): a robot whose route ahead needs what a stuck robot holds is
    /// [`Blocked::Directly`]; one whose route ahead needs what such a robot holds is
    /// [`Blocked::Behind`] (transitively). Robots in `stuck` and robots at their goal are
    /// [`Blocked::No`].
    pub fn blocked_by(&self, ctx: &Ctx<'_>, stuck: &[usize]) -> Vec<Blocked> {
        let n = self.n_robots();
        let mut out = vec![Blocked::No; n];
        let needs = |i: usize, j: usize| {
            ctx.table
                .remaining(i, self.k[i])
                .is_some_and(|r| r.intersects(&self.held_set(ctx, j)))
        };
        let free = |i: usize, out: &[Blocked]| {
            !stuck.contains(&i) && !self.is_done(ctx, i) && out[i] == Blocked::No
        };
        let mut front: Vec<usize> = stuck.iter().copied().filter(|&j| j < n).collect();
        let mut level = Blocked::Directly;
        while !front.is_empty() {
            let next: Vec<usize> = (0..n)
                .filter(|&i| free(i, &out) && front.iter().any(|&j| j != i && needs(i, j)))
                .collect();
            for &i in &next {
                out[i] = level;
            }
            front = next;
            level = Blocked::Behind;
        }
        out
    }
}
