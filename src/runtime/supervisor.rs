//! The supervision core: restart policies, group strategies and restart intensity, as in
//! Erlang/OTP. Pure: it is told when (wall seconds) which actor exited and why, and answers what
//! to do. actix has no restart limit; this is where the limit lives.

use super::ExitReason;
use crate::pipeline::schema::{RestartPolicy, Strategy};
use crate::pipeline::spec::{GroupSpec, Intensity};
use std::collections::{HashMap, VecDeque};

#[derive(Clone, Debug, PartialEq)]
pub enum Decision {
    /// Restart `actor`; first stop `then_restart` (in order) and restart them after it.
    Restart {
        actor: String,
        then_restart: Vec<String>,
    },
    /// The policy says the actor stays down.
    LeaveDown,
    /// Too many restarts: the run must end.
    Escalate {
        group: String,
        restarts: usize,
        intensity: Intensity,
    },
}

pub struct SupervisorCore {
    groups: Vec<(GroupSpec, VecDeque<f64>)>,
    policies: HashMap<String, RestartPolicy>,
}

impl SupervisorCore {
    pub fn new(groups: Vec<GroupSpec>, policies: HashMap<String, RestartPolicy>) -> Self {
        SupervisorCore {
            groups: groups.into_iter().map(|g| (g, VecDeque::new())).collect(),
            policies,
        }
    }

    /// Takes a new configuration; groups that keep their name keep their crash history.
    pub fn reconfigure(
        &mut self,
        groups: Vec<GroupSpec>,
        policies: HashMap<String, RestartPolicy>,
    ) {
        let mut old: HashMap<String, VecDeque<f64>> =
            self.groups.drain(..).map(|(g, h)| (g.name, h)).collect();
        self.groups = groups
            .into_iter()
            .map(|g| {
                let history = old.remove(&g.name).unwrap_or_default();
                (g, history)
            })
            .collect();
        self.policies = policies;
    }

    /// An actor exited without being asked to, at wall time `now`.
    pub fn on_exit(&mut self, now: f64, actor: &str, reason: &ExitReason) -> Decision {
        let policy = self.policies.get(actor).copied().unwrap_or_default();
        let restart = match policy {
            RestartPolicy::Permanent => true,
            RestartPolicy::Transient => reason.is_abnormal(),
            RestartPolicy::Temporary => false,
        };
        if !restart {
            return Decision::LeaveDown;
        }
        let Some((group, history)) = self
            .groups
            .iter_mut()
            .find(|(g, _)| g.members.iter().any(|m| m == actor))
        else {
            return Decision::Restart {
                actor: actor.to_string(),
                then_restart: Vec::new(),
            };
        };
        history.push_back(now);
        while history
            .front()
            .is_some_and(|&t| now - t > group.intensity.within_s)
        {
            history.pop_front();
        }
        if history.len() > group.intensity.max_restarts as usize {
            return Decision::Escalate {
                group: group.name.clone(),
                restarts: history.len(),
                intensity: group.intensity,
            };
        }
        let then_restart = match group.strategy {
            Strategy::OneForOne => Vec::new(),
            Strategy::RestForOne => group
                .members
                .iter()
                .skip_while(|m| *m != actor)
                .skip(1)
                .cloned()
                .collect(),
        };
        Decision::Restart {
            actor: actor.to_string(),
            then_restart,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn core(strategy: Strategy, max_restarts: u32, policy: RestartPolicy) -> SupervisorCore {
        let members: Vec<String> = ["mic", "vad", "tdoa"].map(String::from).to_vec();
        let policies = members.iter().map(|m| (m.clone(), policy)).collect();
        SupervisorCore::new(
            vec![GroupSpec {
                name: "audio".into(),
                strategy,
                members,
                intensity: Intensity {
                    max_restarts,
                    within_s: 10.0,
                },
            }],
            policies,
        )
    }

    fn restart(actor: &str, then: &[&str]) -> Decision {
        Decision::Restart {
            actor: actor.into(),
            then_restart: then.iter().map(|s| s.to_string()).collect(),
        }
    }

    #[test]
    fn one_for_one_restarts_only_the_crashed_actor() {
        let mut s = core(Strategy::OneForOne, 3, RestartPolicy::Permanent);
        assert_eq!(
            s.on_exit(0.0, "vad", &ExitReason::Killed),
            restart("vad", &[])
        );
    }

    #[test]
    fn rest_for_one_restarts_the_members_after_the_crashed_one() {
        let mut s = core(Strategy::RestForOne, 3, RestartPolicy::Permanent);
        assert_eq!(
            s.on_exit(0.0, "mic", &ExitReason::Killed),
            restart("mic", &["vad", "tdoa"])
        );
        assert_eq!(
            s.on_exit(0.0, "vad", &ExitReason::Killed),
            restart("vad", &["tdoa"])
        );
        assert_eq!(
            s.on_exit(0.0, "tdoa", &ExitReason::Killed),
            restart("tdoa", &[])
        );
    }

    #[test]
    fn more_than_max_restarts_within_the_window_escalates() {
        let mut s = core(Strategy::OneForOne, 2, RestartPolicy::Permanent);
        let panic = ExitReason::Panic("x".into());
        assert_eq!(s.on_exit(0.0, "vad", &panic), restart("vad", &[]));
        assert_eq!(s.on_exit(1.0, "tdoa", &panic), restart("tdoa", &[]));
        assert!(matches!(
            s.on_exit(2.0, "vad", &panic),
            Decision::Escalate { restarts: 3, .. }
        ));
    }

    #[test]
    fn crashes_older_than_the_window_do_not_count() {
        let mut s = core(Strategy::OneForOne, 2, RestartPolicy::Permanent);
        let panic = ExitReason::Panic("x".into());
        for t in [0.0, 5.0, 10.5, 16.0, 21.0] {
            assert_eq!(s.on_exit(t, "vad", &panic), restart("vad", &[]), "at {t} s");
        }
    }

    #[test]
    fn policies_decide_who_comes_back() {
        let mut temporary = core(Strategy::OneForOne, 3, RestartPolicy::Temporary);
        assert_eq!(
            temporary.on_exit(0.0, "vad", &ExitReason::Killed),
            Decision::LeaveDown
        );
        let mut transient = core(Strategy::OneForOne, 3, RestartPolicy::Transient);
        assert_eq!(
            transient.on_exit(0.0, "vad", &ExitReason::Shutdown),
            Decision::LeaveDown
        );
        assert_eq!(
            transient.on_exit(0.0, "vad", &ExitReason::Killed),
            restart("vad", &[])
        );
    }

    #[test]
    fn a_reconfigured_group_keeps_its_crash_history() {
        let mut s = core(Strategy::OneForOne, 1, RestartPolicy::Permanent);
        let panic = ExitReason::Panic("x".into());
        assert_eq!(s.on_exit(0.0, "vad", &panic), restart("vad", &[]));
        let groups = s.groups.iter().map(|(g, _)| g.clone()).collect();
        let policies = s.policies.clone();
        s.reconfigure(groups, policies);
        assert!(matches!(
            s.on_exit(1.0, "vad", &panic),
            Decision::Escalate { .. }
        ));
    }
}
