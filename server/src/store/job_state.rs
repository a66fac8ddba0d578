//! The job state machine: queued → running → succeeded | failed(reason) | cancelled.

use stirl_proto::v1::JobState as Wire;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobState {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

impl JobState {
    pub fn is_final(self) -> bool {
        matches!(self, Self::Succeeded | Self::Failed | Self::Cancelled)
    }

    /// Whether the machine may move from `self` to `next`.
    pub fn can_become(self, next: JobState) -> bool {
        use JobState::*;
        matches!((self, next), (Queued, Running) | (Queued, Failed) | (Queued, Cancelled) | (Running, Succeeded) | (Running, Failed) | (Running, Cancelled))
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Self::Queued => "queued",
            Self::Running => "running",
            Self::Succeeded => "succeeded",
            Self::Failed => "failed",
            Self::Cancelled => "cancelled",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        [Self::Queued, Self::Running, Self::Succeeded, Self::Failed, Self::Cancelled].into_iter().find(|st| st.as_str() == s)
    }

    pub fn to_wire(self) -> Wire {
        match self {
            Self::Queued => Wire::Queued,
            Self::Running => Wire::Running,
            Self::Succeeded => Wire::Succeeded,
            Self::Failed => Wire::Failed,
            Self::Cancelled => Wire::Cancelled,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::JobState::*;

    #[test]
    fn final_states_are_final() {
        for from in [Succeeded, Failed, Cancelled] {
            for to in [Queued, Running, Succeeded, Failed, Cancelled] {
                assert!(!from.can_become(to), "{from:?} -> {to:?}");
            }
        }
        assert!(Queued.can_become(Running) && Running.can_become(Failed) && !Running.can_become(Queued));
    }

    #[test]
    fn names_round_trip() {
        for s in [Queued, Running, Succeeded, Failed, Cancelled] {
            assert_eq!(super::JobState::parse(s.as_str()), Some(s));
        }
    }
}
