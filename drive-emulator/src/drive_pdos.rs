//! An emulated drive's PDOs: RPDO1, TPDO1 and TPDO2 with the parameters the master configured
//! (or the profile's power-on ones), and when each TPDO is due: every n-th SYNC for
//! transmission types 1–240, on a change of its data or its event timer for 254/255 (with
//! its inhibit time), as CiA 301 §7.2.2.1 describes.

use std::time::Duration;

use cmor_protocol::Frame;
use cmor_protocol::cia301::NodeId;
use cmor_protocol::cia301::pdo_parameters::{Direction, EVENT_DRIVEN_MANUFACTURER, PdoParameters};
use cmor_protocol::drive_dictionary::default_pdos;
use cmor_protocol::drive_profile::DriveProfile;

/// Which of the drive's PDOs an object index configures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum PdoObject {
    /// 0x14xx / 0x18xx.
    Communication(usize),
    /// 0x16xx / 0x1Axx.
    Mapping(usize),
}

impl PdoObject {
    /// The PDO (0 = RPDO1, 1 = TPDO1, 2 = TPDO2) and part an index is, if it is one of them.
    pub(crate) fn of(index: u16) -> Option<Self> {
        Some(match index {
            0x1400 => Self::Communication(0),
            0x1600 => Self::Mapping(0),
            0x1800 => Self::Communication(1),
            0x1A00 => Self::Mapping(1),
            0x1801 => Self::Communication(2),
            0x1A01 => Self::Mapping(2),
            _ => return None,
        })
    }
}

/// The three PDOs and their transmission state.
#[derive(Debug, Clone)]
pub(crate) struct DrivePdos {
    /// RPDO1, TPDO1, TPDO2.
    pub(crate) parameters: [PdoParameters; 3],
    /// SYNCs counted per TPDO since it last went (synchronous types).
    syncs: [u32; 2],
    /// Per TPDO: when it last went and what it carried (event-driven types).
    last_sent: [Option<(Duration, Frame)>; 2],
}

impl DrivePdos {
    /// The PDOs of a drive of `profile` at node `node`, as at power-on or after a
    /// communication reset.
    pub(crate) fn power_on(profile: DriveProfile, node: NodeId) -> Self {
        let [rpdo1, tpdo1, tpdo2] = default_pdos(profile);
        let params = |direction, cob_base: u32, default: cmor_protocol::dictionary::PdoDefault<'_>| {
            let invalid = if default.valid { 0 } else { cmor_protocol::cia301::pdo_parameters::COB_ID_INVALID };
            PdoParameters::new(
                direction,
                (cob_base + u32::from(node.get())) | invalid,
                default.transmission,
                default.mapping,
            )
        };
        Self {
            parameters: [
                params(Direction::Receive, 0x200, rpdo1),
                params(Direction::Transmit, 0x180, tpdo1),
                params(Direction::Transmit, 0x280, tpdo2),
            ],
            syncs: [0; 2],
            last_sent: [None, None],
        }
    }

    /// RPDO1.
    pub(crate) fn rpdo(&self) -> &PdoParameters {
        &self.parameters[0]
    }

    /// Whether RPDO1 applies its target at the next SYNC (types 0–240) rather than at once.
    pub(crate) fn rpdo_is_synchronous(&self) -> bool {
        self.parameters[0].transmission() <= 240
    }

    /// TPDO `i` (0 = TPDO1).
    pub(crate) fn tpdo(&self, i: usize) -> &PdoParameters {
        &self.parameters[1 + i]
    }

    /// At a SYNC: whether synchronous TPDO `i` goes now (every n-th SYNC of type n).
    pub(crate) fn due_at_sync(&mut self, i: usize) -> bool {
        let tpdo = &self.parameters[1 + i];
        let every = u32::from(tpdo.transmission());
        if !tpdo.is_active() || !(1..=240).contains(&every) {
            return false;
        }
        self.syncs[i] += 1;
        if self.syncs[i] >= every {
            self.syncs[i] = 0;
            true
        } else {
            false
        }
    }

    /// Whether TPDO `i` exists and goes on events (types 254/255) rather than on SYNC.
    #[inline]
    pub(crate) fn is_event_driven(&self, i: usize) -> bool {
        let tpdo = &self.parameters[1 + i];
        tpdo.is_active() && tpdo.transmission() >= EVENT_DRIVEN_MANUFACTURER
    }

    /// Whether event-driven TPDO `i` goes now with `frame`: its data changed or its event timer
    /// ran out, and its inhibit time has passed. Records it as sent when it goes.
    pub(crate) fn due_on_event(&mut self, i: usize, now: Duration, frame: &Frame) -> bool {
        let tpdo = &self.parameters[1 + i];
        if !tpdo.is_active() || tpdo.transmission() < EVENT_DRIVEN_MANUFACTURER {
            return false;
        }
        let inhibit = Duration::from_micros(100 * u64::from(tpdo.read_communication(3).map_or(0, |(v, _)| v)));
        let timer = Duration::from_millis(u64::from(tpdo.event_timer_ms()));
        let due = match &self.last_sent[i] {
            None => true,
            Some((at, last)) => {
                let since = now.saturating_sub(*at);
                since >= inhibit && (last != frame || (!timer.is_zero() && since >= timer))
            }
        };
        if due {
            self.last_sent[i] = Some((now, *frame));
        }
        due
    }

    /// A parameter changed: transmission restarts from scratch.
    pub(crate) fn reconfigured(&mut self) {
        self.syncs = [0; 2];
        self.last_sent = [None, None];
    }
}
