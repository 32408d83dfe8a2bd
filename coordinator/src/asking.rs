//! When a waiting robot asks for more with the full schedule search ([`crate::policy::nudge`]):
//! the one rule of every closed loop that drives on claims (one-shot and lifelong, in process
//! and over processes), kept here so that they cannot drift apart.
//!
//! The caller says, once per control period and per robot, whether the robot stands at the
//! closed exit of what it holds (`claimnav_agent::config::at_closed_exit`, from where it was
//! measured); a robot that has stood there for [`NUDGE_AFTER_S`] and holds nothing ahead of
//! the area it is in asks, the longest wait first. A refused request is not searched again
//! until the claims have changed (the caller's `version`). When a robot asks changes nothing
//! the verifiers check: their adversary may make any robot that holds nothing ahead ask at any
//! moment.

/// How long a robot waits at the end of its claims before it asks with the full schedule
/// search, s. 0.2 s, one control period at the default 5 Hz: a robot asks as soon as it has
/// slowed at an exit it may not cross. It was 1 s before `e4fc405`; over 16 seeds of S4's
/// lifelong fleet the change is within the noise (0.4 points less waiting, 0.7 % fewer tasks:
/// docs/BENCHMARKS.md, "Kept at `e4fc405`").
pub const NUDGE_AFTER_S: f64 = 0.2;

/// The largest one-shot fleet whose robots ask ([`crate::policy::ClaimParams::asks`]). A
/// request is a schedule search of the whole fleet: up to 40 robots its cost is measured and
/// verified (S1–S4, xl with 30 and 40 robots: docs/VERIFICATION.md), while a hundred robots
/// asking made an in-process run of `gen100` take more than 24 minutes instead of about a
/// minute, and the verifier's random runs there several minutes each, with the progress
/// fallback's searches running out of budget in the states requests lead to (docs/BENCHMARKS.md,
/// "A hundred robots in process"). Larger fleets drive on the claims alone, as before issue 11's
/// requests, until the search is cheap enough at that size.
pub const ASK_MAX_ROBOTS: usize = 40;

/// Per robot: how long it has stood at the closed exit of what it holds, and the claims'
/// version at which its last request was refused.
#[derive(Debug, Clone)]
pub struct ExitWaits {
    waited_s: Vec<f64>,
    refused_at: Vec<Option<u64>>,
}

impl ExitWaits {
    pub fn new(robots: usize) -> Self {
        Self {
            waited_s: vec![0.0; robots],
            refused_at: vec![None; robots],
        }
    }

    /// Robot `i` was seen (once per control period of `dt_s`): at the closed exit, or not.
    pub fn observe(&mut self, i: usize, at_closed_exit: bool, dt_s: f64) {
        if let Some(w) = self.waited_s.get_mut(i) {
            *w = if at_closed_exit { *w + dt_s } else { 0.0 };
        }
    }

    /// Robot `i` is out of the fleet's traffic (gone, or a robot whose wait is not counted).
    pub fn forget(&mut self, i: usize) {
        self.observe(i, false, 0.0);
    }

    /// The robots that ask now, the longest wait first (in robot order the policy already
    /// favours low ids): those that have waited [`NUDGE_AFTER_S`] and are `stuck` (on their
    /// way, holding nothing ahead of their area). Ask each that [`ExitWaits::may_ask`], in
    /// this order, each on the claims after the grants before it, and say how it went
    /// ([`ExitWaits::answered`]).
    pub fn asking(&self, stuck: impl Fn(usize) -> bool) -> Vec<usize> {
        let mut asking: Vec<usize> = (0..self.waited_s.len())
            .filter(|&i| self.waited_s[i] >= NUDGE_AFTER_S && stuck(i))
            .collect();
        asking.sort_by(|&a, &b| {
            self.waited_s[b]
                .total_cmp(&self.waited_s[a])
                .then(a.cmp(&b))
        });
        asking
    }

    /// Whether robot `i` may ask at this `version` of the claims: it was not refused at it.
    pub fn may_ask(&self, i: usize, version: u64) -> bool {
        self.refused_at.get(i).is_some_and(|r| *r != Some(version))
    }

    /// Robot `i` asked at `version` of the claims: granted (its wait starts anew), or refused
    /// (not asked again before the claims change).
    pub fn answered(&mut self, i: usize, granted: bool, version: u64) {
        if i < self.waited_s.len() {
            if granted {
                self.waited_s[i] = 0.0;
            }
            self.refused_at[i] = (!granted).then_some(version);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Asks as a caller does: those that may, in order, granting `grant`'s.
    fn ask(
        w: &mut ExitWaits,
        version: u64,
        stuck: impl Fn(usize) -> bool,
        grant: &[usize],
    ) -> Vec<usize> {
        let mut asked = Vec::new();
        for i in w.asking(stuck) {
            if w.may_ask(i, version) {
                asked.push(i);
                w.answered(i, grant.contains(&i), version);
            }
        }
        asked
    }

    #[test]
    fn the_longest_wait_asks_first_and_a_refusal_is_not_asked_again_until_the_claims_change() {
        let mut w = ExitWaits::new(3);
        for _ in 0..3 {
            w.observe(0, true, 0.2);
        }
        w.observe(1, true, 0.2);
        w.observe(2, true, 0.1); // not long enough yet
        assert_eq!(ask(&mut w, 7, |_| true, &[0]), vec![0, 1]);
        // Robot 0 was granted (its wait starts anew); robot 1 was refused at version 7: not
        // asked again at 7, asked at 8.
        w.observe(1, true, 0.2);
        assert_eq!(ask(&mut w, 7, |_| true, &[]), Vec::<usize>::new());
        assert_eq!(ask(&mut w, 8, |_| true, &[]), vec![1]);
        // Moving on from the exit starts the wait anew; a robot not stuck does not ask.
        w.observe(1, false, 0.2);
        w.observe(2, true, 0.2);
        assert_eq!(ask(&mut w, 9, |i| i != 2, &[]), Vec::<usize>::new());
        assert_eq!(ask(&mut w, 9, |_| true, &[]), vec![2]);
    }
}
