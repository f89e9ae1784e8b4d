//! A follower's part in the convoy's joins and leaves now (following, joining, making room,
//! re-linked, leaving, left): set by the service's orders and the Supervisor that carries
//! them out, read by everything that shows a convoy (`/status`, `/metrics`, `ctl status`,
//! the live view). A room of its own: the Supervisors write it and the metrics report it.

/// What a follower is doing in the convoy now.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub enum Role {
    /// Following its leader at the band's distance (no join or leave under way).
    #[default]
    Following = 0,
    /// Joined: closing up to its leader in gap mode (from the side lane for `--after`).
    Joining = 1,
    /// Falling back so that a joiner can move in front of it.
    MakingRoom = 2,
    /// Given a new leader (the one ahead left, or a joiner moved in): closing the gap.
    Relinked = 3,
    /// Pulling out to the side; it stops and its Supervisor ends.
    Leaving = 4,
    /// Left the convoy in this run: driven by nobody.
    Left = 5,
}

impl Role {
    /// Every role, in the order of their numbers (the metrics' state set).
    pub const ALL: [Role; 6] = [
        Role::Following,
        Role::Joining,
        Role::MakingRoom,
        Role::Relinked,
        Role::Leaving,
        Role::Left,
    ];

    /// As JSON, the metrics' `role` label and the live view name it.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Following => "following",
            Role::Joining => "joining",
            Role::MakingRoom => "making_room",
            Role::Relinked => "relinked",
            Role::Leaving => "leaving",
            Role::Left => "left",
        }
    }

    /// The role numbered `n` (`Following` for a number no role has).
    pub fn from_u8(n: u8) -> Role {
        Role::ALL.get(usize::from(n)).copied().unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_and_names_round_trip() {
        for r in Role::ALL {
            assert_eq!(Role::from_u8(r as u8), r);
        }
        let names: std::collections::BTreeSet<_> = Role::ALL.iter().map(|r| r.as_str()).collect();
        assert_eq!(names.len(), Role::ALL.len());
        assert_eq!(Role::from_u8(200), Role::Following);
    }
}
