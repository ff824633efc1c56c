//! A SubDevice: an ESC, its SII, its CoE dictionary and its application, with the AL state
//! machine, the process data packed from and unpacked into the dictionary by the PDO
//! assignment and mapping, the SyncManager watchdog, and the application's emergencies in the
//! mailbox.

use crate::al::{AlState, AlStatusCode};
use crate::dictionary::CoeDictionary;
use crate::emergency::Emergency;
use crate::esc::{ChainPosition, Esc, EscEvents};
use crate::frame::DatagramSpan;
use crate::mailbox::CoeMailbox;
use crate::registers as reg;
use crate::segment_fault::Misbehaviour;
use crate::sii::{SiiSpec, SyncManagerUse};
use crate::sync_manager::{SyncManager, SyncManagerDirection, SyncManagerMode};
use crate::sync0_stats::Sync0Stats;

/// The SubDevice's own behaviour, behind its PDI.
pub trait Application: std::any::Any + Send {
    /// Before each frame: bring the inputs in the dictionary up to date.
    fn update(&mut self, dictionary: &mut CoeDictionary, state: AlState, now_ns: u64);
    /// Time passes without a frame (ramps, timers).
    fn tick(&mut self, _dictionary: &mut CoeDictionary, _state: AlState, _now_ns: u64) {}
    /// The MainDevice's outputs are in the dictionary (in OP).
    fn outputs(&mut self, _dictionary: &mut CoeDictionary, _now_ns: u64) {}
    /// The AL state changed (outputs are to be held safe below OP).
    fn state_changed(&mut self, _dictionary: &mut CoeDictionary, _from: AlState, _to: AlState) {}
    /// Whether it can be made to fault ([`Self::raise_fault`]): a drive can, a sensor cannot.
    fn can_raise_faults(&self) -> bool {
        false
    }
    /// An error inside the device (over-current, say) with this error code: a drive goes to
    /// its fault reaction. Returns whether it took it.
    fn raise_fault(&mut self, _dictionary: &mut CoeDictionary, _error_code: u16) -> bool {
        false
    }
    /// The next emergency it has to signal, oldest first.
    fn take_emergency(&mut self) -> Option<Emergency> {
        None
    }
}

/// What a SubDevice did that its owner may want to know.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SubDeviceEvent {
    /// It changed AL state.
    StateChanged {
        /// Before.
        from: AlState,
        /// After.
        to: AlState,
    },
    /// It refused a transition or left a state with an error.
    Error {
        /// The state it is in.
        state: AlState,
        /// Why.
        code: AlStatusCode,
    },
}

/// One SubDevice.
pub struct SubDevice {
    esc: Esc,
    sii: SiiSpec,
    dictionary: CoeDictionary,
    application: Box<dyn Application>,
    state: AlState,
    last_outputs_ns: Option<u64>,
    events: Vec<SubDeviceEvent>,
    /// Outputs written since the last SYNC0, applied at the next one (DC synchronous mode).
    outputs_pending: bool,
    /// The next SYNC0 (system time), once SYNC0 runs.
    next_sync0_ns: Option<u64>,
    sync0_events: u64,
    /// The system time the pending outputs arrived at.
    outputs_arrived_system_ns: Option<u64>,
    sync0_stats: Sync0Stats,
    /// Where it was wired in the chain (port 1's link when no cable is cut).
    wired: ChainPosition,
    /// What a fault on the segment makes it do wrong.
    misbehaviour: Misbehaviour,
    /// Its mailbox's CoE server.
    coe: CoeMailbox,
    /// Whether its emergencies go into the mailbox (the MainDevice copes with them).
    coe_emergencies: bool,
    /// Emergencies put into the mailbox.
    emergencies_sent: u64,
    /// The mailbox counter of the last message it sent unasked (1–7).
    unsolicited_counter: u8,
}

impl std::fmt::Debug for SubDevice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SubDevice").field("name", &self.sii.name).field("state", &self.state).finish()
    }
}

/// A PDO mapping entry as 0x1600/0x1A00 hold it: index, sub-index, length in bits.
fn mapping_entry(raw: u32) -> (u16, u8, u8) {
    ((raw >> 16) as u16, (raw >> 8) as u8, raw as u8)
}

impl SubDevice {
    /// A SubDevice in INIT.
    pub fn new(
        sii: SiiSpec,
        dictionary: CoeDictionary,
        application: Box<dyn Application>,
        position: ChainPosition,
    ) -> Self {
        let esc = Esc::new(sii.image(), position);
        Self {
            esc,
            sii,
            dictionary,
            application,
            state: AlState::Init,
            last_outputs_ns: None,
            events: Vec::new(),
            outputs_pending: false,
            next_sync0_ns: None,
            sync0_events: 0,
            outputs_arrived_system_ns: None,
            sync0_stats: Sync0Stats::default(),
            wired: position,
            misbehaviour: Misbehaviour::default(),
            coe: CoeMailbox::default(),
            coe_emergencies: false,
            emergencies_sent: 0,
            unsolicited_counter: 0,
        }
    }

    /// Whether its application's emergencies go into its mailbox as CoE emergencies (off:
    /// they are dropped, for a MainDevice that cannot take them).
    pub fn set_coe_emergencies(&mut self, on: bool) {
        self.coe_emergencies = on;
    }

    /// CoE emergencies it put into its mailbox.
    pub fn emergencies_sent(&self) -> u64 {
        self.emergencies_sent
    }

    /// Whether its application can be made to fault (see [`Application::raise_fault`]).
    pub fn can_raise_faults(&self) -> bool {
        self.application.can_raise_faults()
    }

    /// An error inside the device (see [`Application::raise_fault`]); whether it took it.
    pub fn raise_fault(&mut self, error_code: u16) -> bool {
        let taken = self.application.raise_fault(&mut self.dictionary, error_code);
        self.send_emergencies();
        taken
    }

    /// Puts the application's emergencies into the mailbox: with emergencies on and a
    /// mailbox that works (PREOP or above, SyncManager 1 enabled and large enough); else they
    /// are lost, as a SubDevice's are with no mailbox to put them in.
    fn send_emergencies(&mut self) {
        while let Some(emergency) = self.application.take_emergency() {
            let sm = self.esc.sync_manager(1);
            let message = emergency.mailbox_message(self.unsolicited_counter % 7 + 1);
            let mailbox_works = self.sii.mailbox.is_some()
                && self.state >= AlState::PreOp
                && sm.enabled
                && usize::from(sm.len) >= message.len()
                && !self.misbehaviour.mailbox_silent;
            if self.coe_emergencies && mailbox_works {
                self.unsolicited_counter = self.unsolicited_counter % 7 + 1;
                self.esc.answer_mailbox(message);
                self.emergencies_sent += 1;
            }
        }
    }

    /// Its AL state.
    pub fn state(&self) -> AlState {
        self.state
    }

    /// Its SII.
    pub fn sii(&self) -> &SiiSpec {
        &self.sii
    }

    /// Its dictionary.
    pub fn dictionary(&self) -> &CoeDictionary {
        &self.dictionary
    }

    /// Its dictionary, for its owner (settings at power-on).
    pub fn dictionary_mut(&mut self) -> &mut CoeDictionary {
        &mut self.dictionary
    }

    /// Its ESC.
    pub fn esc(&self) -> &Esc {
        &self.esc
    }

    /// Its ESC, for the segment (frame timing).
    pub(crate) fn esc_mut(&mut self) -> &mut Esc {
        &mut self.esc
    }

    /// Sets its local clock's reading at segment time 0.
    pub fn set_clock_at_zero(&mut self, ns: u64) {
        self.esc.set_clock_at_zero(ns);
    }

    /// What a fault on the segment makes it do wrong, from now on.
    pub(crate) fn set_misbehaviour(&mut self, misbehaviour: Misbehaviour) {
        self.misbehaviour = misbehaviour;
    }

    /// Port 1's link down (a cut cable behind it) or back as wired.
    pub(crate) fn set_port1_link(&mut self, up: bool) {
        self.esc.set_port1_link(up, self.wired);
    }

    /// SYNC0 events so far (with DC synchronisation active).
    pub fn sync0_events(&self) -> u64 {
        self.sync0_events
    }

    /// How its outputs met its SYNC0 events in OP.
    pub fn sync0_stats(&self) -> &Sync0Stats {
        &self.sync0_stats
    }

    /// Its application.
    pub fn application_mut(&mut self) -> &mut dyn Application {
        self.application.as_mut()
    }

    /// What happened since the last call.
    pub fn take_events(&mut self) -> Vec<SubDeviceEvent> {
        std::mem::take(&mut self.events)
    }

    /// The SyncManager the SII gives for `usage` (outputs, inputs).
    fn sync_manager_for(&self, usage: SyncManagerUse) -> Option<usize> {
        self.sii.sync_managers.iter().position(|sm| sm.usage == usage)
    }

    /// The mapped entries of the PDOs assigned to SyncManager `sm`: from 0x1C10 + `sm` with
    /// CoE, from the SII's PDOs without.
    fn mapping(&self, sm: u8) -> Vec<(u16, u8, u8)> {
        if self.sii.mailbox.is_some() {
            let assignment = 0x1C10 + u16::from(sm);
            let count = self.dictionary.value_u32(assignment, 0) as u8;
            let mut entries = Vec::new();
            for i in 1..=count {
                let pdo = self.dictionary.value_u32(assignment, i) as u16;
                let n = self.dictionary.value_u32(pdo, 0) as u8;
                entries.extend((1..=n).map(|j| mapping_entry(self.dictionary.value_u32(pdo, j))));
            }
            entries
        } else {
            self.sii
                .rx_pdos
                .iter()
                .chain(&self.sii.tx_pdos)
                .filter(|p| p.sync_manager == sm)
                .flat_map(|p| p.entries.iter().map(|e| (e.index, e.sub, e.bits)))
                .collect()
        }
    }

    fn mapped_bytes(&self, sm: usize) -> usize {
        self.mapping(sm as u8).iter().map(|(_, _, bits)| usize::from(*bits)).sum::<usize>().div_ceil(8)
    }

    /// Passes one frame through: inputs refreshed first, the ESC's part, then what its
    /// application makes of it.
    pub fn process(&mut self, frame: &mut [u8], spans: &[DatagramSpan], now_ns: u64) {
        // SYNC0 events before the frame's arrival apply what came before it.
        self.run_sync0(now_ns);
        self.check_watchdog(now_ns);
        self.application.update(&mut self.dictionary, self.state, now_ns);
        if self.state >= AlState::SafeOp {
            self.pack_inputs();
        }
        let mut events = EscEvents::default();
        self.esc.process(frame, spans, &mut events);
        if let Some(value) = events.al_control {
            self.on_al_control(value);
        }
        if let Some(request) = events.mailbox_request {
            self.esc.mailbox_request_taken();
            let capacity = usize::from(self.esc.sync_manager(1).len);
            // A silent mailbox takes the request and never answers.
            if !self.misbehaviour.mailbox_silent
                && let Ok(answers) = self.coe.serve(&request, &mut self.dictionary, self.state, capacity)
            {
                for answer in answers {
                    self.esc.answer_mailbox(answer);
                }
            }
        }
        if events.outputs_written && !self.misbehaviour.outputs_ignored {
            self.last_outputs_ns = Some(now_ns);
            if self.state == AlState::Op {
                if self.esc.sync0().is_some() {
                    // DC synchronous: the outputs take effect at the next SYNC0.
                    // (Before the first SYNC0 — its start lies ahead — nothing is lost yet.)
                    if self.outputs_pending && self.sync0_stats.applied > 0 {
                        self.sync0_stats.overwritten += 1;
                    }
                    self.outputs_pending = true;
                    self.outputs_arrived_system_ns = Some(self.esc.system_time_ns(now_ns));
                } else {
                    self.apply_outputs(now_ns);
                }
            }
        }
        self.run_sync0(now_ns);
        self.send_emergencies();
    }

    fn apply_outputs(&mut self, now_ns: u64) {
        self.unpack_outputs();
        self.application.outputs(&mut self.dictionary, now_ns);
    }

    /// SYNC0 events up to `now_ns`: each applies the outputs written since the one before.
    fn run_sync0(&mut self, now_ns: u64) {
        let Some((start, cycle)) = self.esc.sync0() else {
            self.next_sync0_ns = None;
            return;
        };
        let system = self.esc.system_time_ns(now_ns);
        // System time is a 64-bit register that wraps (a negative offset puts the first
        // nanoseconds just below 2^64): times are compared by their wrapping difference.
        let before = |a: u64, b: u64| (b.wrapping_sub(a) as i64) > 0;
        let mut next = self.next_sync0_ns.unwrap_or(start);
        if before(next, start) {
            next = start;
        }
        let mut fired = None;
        let behind = system.wrapping_sub(next) as i64;
        if behind >= 0 {
            // Every SYNC0 from `next` to `system`, counted at once (a long pause is many).
            let events = behind as u64 / cycle + 1;
            if self.state == AlState::Op {
                // Every SYNC0 but the last that passed here found nothing new.
                if self.sync0_stats.applied > 0 {
                    self.sync0_stats.without_new_outputs += events - 1;
                }
                fired = Some(next.wrapping_add((events - 1) * cycle));
            }
            next = next.wrapping_add(events * cycle);
            self.sync0_events += events;
        }
        self.next_sync0_ns = Some(next);
        if let Some(at) = fired {
            if self.outputs_pending {
                self.outputs_pending = false;
                let arrived = self.outputs_arrived_system_ns.take().unwrap_or(at);
                self.sync0_stats.applied((at.wrapping_sub(arrived) as i64).max(0) as u64);
                self.apply_outputs(now_ns);
            } else if self.sync0_stats.applied > 0 {
                self.sync0_stats.without_new_outputs += 1;
            }
        }
    }

    /// The segment time of its next SYNC0, when SYNC0 runs and its time is known.
    pub fn next_sync0_ns(&self) -> Option<u64> {
        let (start, _) = self.esc.sync0()?;
        let next = self.next_sync0_ns.filter(|&next| (next.wrapping_sub(start) as i64) >= 0).unwrap_or(start);
        // System time = the local clock + the offset; the local clock = its reading at 0 + ns.
        let at_zero = self.esc.system_time_ns(0);
        let ahead = next.wrapping_sub(at_zero) as i64;
        u64::try_from(ahead).ok()
    }

    /// Advances time without a frame (the watchdog and SYNC0 run on their own).
    pub fn tick(&mut self, now_ns: u64) {
        self.check_watchdog(now_ns);
        self.run_sync0(now_ns);
        self.application.tick(&mut self.dictionary, self.state, now_ns);
        self.send_emergencies();
    }

    /// Where each mapped entry of the SyncManager for `usage` lies in memory: (index, sub,
    /// byte range), as far as the SyncManager's buffer reaches.
    fn layout(&self, usage: SyncManagerUse) -> Vec<(u16, u8, std::ops::Range<usize>)> {
        let Some(n) = self.sync_manager_for(usage) else { return Vec::new() };
        let area = self.esc.sync_manager(n).area(self.esc.memory().len());
        let (mut at, end) = (area.start, area.end);
        let mut layout = Vec::new();
        for (index, sub, bits) in self.mapping(n as u8) {
            let len = usize::from(bits) / 8;
            if at + len > end {
                break;
            }
            layout.push((index, sub, at..at + len));
            at += len;
        }
        layout
    }

    fn pack_inputs(&mut self) {
        for (index, sub, range) in self.layout(SyncManagerUse::Inputs) {
            if let Ok(value) = self.dictionary.upload(index, sub) {
                let k = range.len().min(value.len());
                let value = value[..k].to_vec();
                self.esc.memory_mut()[range.start..range.start + k].copy_from_slice(&value);
            }
        }
    }

    fn unpack_outputs(&mut self) {
        for (index, sub, range) in self.layout(SyncManagerUse::Outputs) {
            let bytes = self.esc.memory()[range].to_vec();
            self.dictionary.set(index, sub, &bytes);
        }
    }

    fn watchdog_ns(&self) -> u64 {
        let divider = u64::from(self.esc.register16(reg::WATCHDOG_DIVIDER));
        let time = u64::from(self.esc.register16(reg::SM_WATCHDOG_TIME));
        (divider + 2) * 40 * time
    }

    fn check_watchdog(&mut self, now_ns: u64) {
        let Some(n) = self.sync_manager_for(SyncManagerUse::Outputs) else { return };
        let sm = self.esc.sync_manager(n);
        let watched = sm.enabled && sm.control & 0x40 != 0 && self.mapped_bytes(n) > 0;
        if self.state != AlState::Op || !watched || self.watchdog_ns() == 0 {
            return;
        }
        // Counting from OP's first moment: outputs never written expire it too.
        let since = *self.last_outputs_ns.get_or_insert(now_ns);
        if now_ns.saturating_sub(since) > self.watchdog_ns() {
            self.fail(AlState::SafeOp, AlStatusCode::SyncManagerWatchdog);
        }
    }

    fn set_state(&mut self, to: AlState) {
        let from = self.state;
        if from == to {
            return;
        }
        self.state = to;
        if to == AlState::Init {
            self.esc.reset_mailbox();
            self.coe.reset();
        }
        if to == AlState::Op {
            self.last_outputs_ns = None;
        }
        let error = self.esc.register16(reg::AL_STATUS) & 0x10;
        self.esc.set_register16(reg::AL_STATUS, u16::from(to.code()) | error);
        self.application.state_changed(&mut self.dictionary, from, to);
        self.events.push(SubDeviceEvent::StateChanged { from, to });
    }

    /// Enters `state` with the error flag set and `code` in 0x0134.
    fn fail(&mut self, state: AlState, code: AlStatusCode) {
        self.set_state(state);
        self.esc.set_register16(reg::AL_STATUS, u16::from(state.code()) | 0x10);
        self.esc.set_register16(reg::AL_STATUS_CODE, code.code());
        self.events.push(SubDeviceEvent::Error { state, code });
    }

    /// Leaves its state for `state` (if lower) with `code` and the error flag, as an
    /// application that detects a fault does (a fault on the segment).
    pub fn force_error(&mut self, state: AlState, code: AlStatusCode) {
        self.fail(state.min(self.state), code);
    }

    fn on_al_control(&mut self, value: u16) {
        let ack = value & 0x10 != 0;
        if ack {
            self.esc.set_register16(reg::AL_STATUS, u16::from(self.state.code()));
            self.esc.set_register16(reg::AL_STATUS_CODE, 0);
        } else if self.esc.register16(reg::AL_STATUS) & 0x10 != 0 {
            // The error stays until the MainDevice acknowledges it.
            return;
        }
        let Some(target) = AlState::from_code((value & 0x0F) as u8) else {
            self.fail(self.state, AlStatusCode::UnknownState);
            return;
        };
        match self.transition(target) {
            Ok(()) => self.set_state(target),
            Err(code) => self.fail(self.state, code),
        }
    }

    fn transition(&self, target: AlState) -> Result<(), AlStatusCode> {
        use AlState::*;
        match (self.state, target) {
            (_, Bootstrap) => Err(AlStatusCode::BootstrapNotSupported),
            (from, to) if to <= from => Ok(()),
            (Init, PreOp) => self.check_mailbox(),
            (PreOp, SafeOp) => self.check_process_data(),
            (SafeOp, Op) => self.misbehaviour.refuse_op.map_or(Ok(()), Err),
            _ => Err(AlStatusCode::InvalidStateChange),
        }
    }

    fn check_mailbox(&self) -> Result<(), AlStatusCode> {
        let Some([out_start, out_len, in_start, in_len]) = self.sii.mailbox else { return Ok(()) };
        let ok = |sm: SyncManager, start: u16, len: u16, direction: SyncManagerDirection| {
            sm.enabled
                && sm.start == start
                && sm.len == len
                && sm.mode() == SyncManagerMode::Mailbox
                && sm.direction() == direction
        };
        if ok(self.esc.sync_manager(0), out_start, out_len, SyncManagerDirection::MainDeviceWrites)
            && ok(self.esc.sync_manager(1), in_start, in_len, SyncManagerDirection::MainDeviceReads)
        {
            Ok(())
        } else {
            Err(AlStatusCode::InvalidMailboxConfiguration)
        }
    }

    fn check_process_data(&self) -> Result<(), AlStatusCode> {
        let ok = |sm: SyncManager, len: usize, direction: SyncManagerDirection| {
            len == 0
                || sm.enabled
                    && usize::from(sm.len) == len
                    && sm.mode() == SyncManagerMode::Buffered
                    && sm.direction() == direction
        };
        if let Some(n) = self.sync_manager_for(SyncManagerUse::Outputs)
            && !ok(self.esc.sync_manager(n), self.mapped_bytes(n), SyncManagerDirection::MainDeviceWrites)
        {
            return Err(AlStatusCode::InvalidOutputConfiguration);
        }
        if let Some(n) = self.sync_manager_for(SyncManagerUse::Inputs)
            && !ok(self.esc.sync_manager(n), self.mapped_bytes(n), SyncManagerDirection::MainDeviceReads)
        {
            return Err(AlStatusCode::InvalidInputConfiguration);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{build, datagrams, working_counter};
    use crate::mailbox;
    use crate::robot::{Cia402Drive, drive_dictionary, drive_sii};

    fn drive() -> SubDevice {
        SubDevice::new(drive_sii(1), drive_dictionary(1), Box::new(Cia402Drive::default()), ChainPosition::Last)
    }

    /// Sends one datagram at `now_ns`; returns its data and working counter.
    fn send(sub_device: &mut SubDevice, now_ns: u64, datagram: (u8, u32, &[u8])) -> (Vec<u8>, u16) {
        let (command, address, data) = datagram;
        let mut frame = build([0x10; 6], &[(command, 0, address, data)]);
        let spans = datagrams(&frame).unwrap();
        sub_device.process(&mut frame, &spans, now_ns);
        let span = datagrams(&frame).unwrap()[0];
        (frame[span.data()].to_vec(), working_counter(&frame, &span))
    }

    fn bwr(register: u16, data: &[u8]) -> (u8, u32, &[u8]) {
        (0x08, u32::from(register) << 16, data)
    }

    fn request(sub_device: &mut SubDevice, now_ns: u64, state: u16) -> (u16, u16) {
        send(sub_device, now_ns, bwr(reg::AL_CONTROL, &state.to_le_bytes()));
        (sub_device.esc.register16(reg::AL_STATUS), sub_device.esc.register16(reg::AL_STATUS_CODE))
    }

    fn sm(start: u16, len: u16, control: u8) -> [u8; 8] {
        let [s0, s1] = start.to_le_bytes();
        let [l0, l1] = len.to_le_bytes();
        [s0, s1, l0, l1, control, 0, 1, 0]
    }

    fn configure_mailbox(sub_device: &mut SubDevice) {
        send(sub_device, 0, bwr(reg::SM_BASE, &sm(0x1000, 128, 0x26)));
        send(sub_device, 0, bwr(reg::SM_BASE + 8, &sm(0x1080, 128, 0x22)));
    }

    fn configure_process_data(sub_device: &mut SubDevice, outputs_len: u16) {
        send(sub_device, 0, bwr(reg::SM_BASE + 16, &sm(0x1100, outputs_len, 0x64)));
        send(sub_device, 0, bwr(reg::SM_BASE + 24, &sm(0x1180, 12, 0x20)));
    }

    #[test]
    fn preop_needs_the_mailbox_the_sii_describes() {
        let mut drive = drive();
        assert_eq!(request(&mut drive, 0, 0x02), (0x11, AlStatusCode::InvalidMailboxConfiguration.code()));
        // The error stays until acknowledged: a plain request is ignored.
        configure_mailbox(&mut drive);
        assert_eq!(request(&mut drive, 0, 0x02), (0x11, 0x16));
        assert_eq!(request(&mut drive, 0, 0x12), (0x02, 0));
    }

    #[test]
    fn a_state_cannot_be_skipped_and_bootstrap_is_refused() {
        let mut drive = drive();
        assert_eq!(request(&mut drive, 0, 0x08), (0x11, AlStatusCode::InvalidStateChange.code()));
        assert_eq!(request(&mut drive, 0, 0x13), (0x11, AlStatusCode::BootstrapNotSupported.code()));
        assert_eq!(request(&mut drive, 0, 0x15), (0x11, AlStatusCode::UnknownState.code()));
    }

    #[test]
    fn safeop_needs_sync_managers_as_long_as_the_pdo_mapping() {
        let mut drive = drive();
        configure_mailbox(&mut drive);
        request(&mut drive, 0, 0x02);
        configure_process_data(&mut drive, 4);
        assert_eq!(request(&mut drive, 0, 0x04), (0x12, AlStatusCode::InvalidOutputConfiguration.code()));
        configure_process_data(&mut drive, 6);
        assert_eq!(request(&mut drive, 0, 0x14), (0x04, 0));
    }

    /// A CoE SDO download of `data` to `index:sub` through the mailbox; the answer's command.
    fn sdo_download(drive: &mut SubDevice, index: u16, sub: u8, data: &[u8]) -> u8 {
        let [lo, hi] = index.to_le_bytes();
        let command = 0x23 | ((4 - data.len() as u8) << 2);
        let mut sdo = vec![command, lo, hi, sub, 0, 0, 0, 0];
        sdo[4..4 + data.len()].copy_from_slice(data);
        let mut request = mailbox::sdo_request(1, &sdo);
        request.resize(128, 0);
        send(drive, 0, (0x08, 0x1000 << 16, &request));
        send(drive, 0, (0x07, 0x1080 << 16, &[0; 128])).0[8]
    }

    #[test]
    fn a_remapped_pdo_changes_the_sync_manager_length_safeop_expects() {
        let mut drive = drive();
        configure_mailbox(&mut drive);
        request(&mut drive, 0, 0x02);
        // RxPDO 0x1600 down to the controlword alone: 2 bytes of outputs.
        assert_eq!(sdo_download(&mut drive, 0x1600, 0, &[1]), 0x60);
        configure_process_data(&mut drive, 6);
        assert_eq!(request(&mut drive, 0, 0x04).1, AlStatusCode::InvalidOutputConfiguration.code());
        request(&mut drive, 0, 0x12);
        configure_process_data(&mut drive, 2);
        assert_eq!(request(&mut drive, 0, 0x04), (0x04, 0));
        // In SAFEOP the mapping is fixed.
        assert_eq!(sdo_download(&mut drive, 0x1600, 0, &[2]), 0x80);
    }

    fn to_op(drive: &mut SubDevice) {
        configure_mailbox(drive);
        request(drive, 0, 0x02);
        configure_process_data(drive, 6);
        request(drive, 0, 0x04);
        request(drive, 0, 0x08);
        assert_eq!(drive.state(), AlState::Op);
    }

    /// What SyncManager 1 holds for the MainDevice now: the message and the read's working
    /// counter (0: the mailbox was empty).
    fn read_mailbox(drive: &mut SubDevice, now_ns: u64) -> (Vec<u8>, u16) {
        send(drive, now_ns, (0x07, 0x1080 << 16, &[0; 128]))
    }

    #[test]
    fn a_drive_fault_puts_a_coe_emergency_in_the_mailbox_and_its_reset_another_with_code_zero() {
        let mut drive = drive();
        drive.set_coe_emergencies(true);
        to_op(&mut drive);
        // Operation enabled, then over-current.
        for controlword in [0x06u16, 0x07, 0x0F] {
            let [lo, hi] = controlword.to_le_bytes();
            send(&mut drive, 1_000_000, (0x08, 0x1100 << 16, &[lo, hi, 0, 0, 0, 0]));
        }
        assert!(drive.raise_fault(0x2310));
        let (message, wkc) = read_mailbox(&mut drive, 2_000_000);
        let emergency = Emergency { error_code: 0x2310, error_register: 0x01, data: [0; 5] };
        assert_eq!((Emergency::from_mailbox_message(&message), wkc), (Some(emergency), 1));
        assert_eq!(drive.dictionary().value_u32(0x603F, 0), 0x2310);
        // The fault reaction ramps to standstill, then *fault* (the outputs kept fresh, as a
        // MainDevice's cycle does); a reset clears it.
        for ms in (10..=500).step_by(10) {
            send(&mut drive, ms * 1_000_000, (0x08, 0x1100 << 16, &[0x0F, 0, 0, 0, 0, 0]));
        }
        assert_eq!(drive.dictionary().value_u32(0x6041, 0) & 0x4F, 0x08, "statusword says fault");
        send(&mut drive, 501_000_000, (0x08, 0x1100 << 16, &[0x80, 0, 0, 0, 0, 0]));
        let (message, _) = read_mailbox(&mut drive, 502_000_000);
        let cleared = Emergency { error_code: 0, error_register: 0, data: [0; 5] };
        assert_eq!(Emergency::from_mailbox_message(&message), Some(cleared));
        assert_eq!((drive.dictionary().value_u32(0x603F, 0), drive.emergencies_sent()), (0, 2));
    }

    #[test]
    fn with_coe_emergencies_off_a_drive_fault_leaves_the_mailbox_empty() {
        let mut drive = drive();
        to_op(&mut drive);
        assert!(drive.raise_fault(0x2310));
        assert_eq!(read_mailbox(&mut drive, 2_000_000).1, 0, "nothing to read");
        assert_eq!(drive.emergencies_sent(), 0);
        assert_eq!(drive.dictionary().value_u32(0x603F, 0), 0x2310, "the code is in 0x603F all the same");
    }

    #[test]
    fn outputs_not_refreshed_within_the_watchdog_time_drop_the_sub_device_to_safeop() {
        let mut drive = drive();
        to_op(&mut drive);
        // 100 ms (2498 + 2) · 40 ns · 1000 by default: refreshed at 50 ms, still OP at 140 ms.
        send(&mut drive, 50_000_000, (0x08, 0x1100 << 16, &[0x0F, 0, 0, 0, 0, 0]));
        send(&mut drive, 140_000_000, (0x07, u32::from(reg::AL_STATUS) << 16, &[0, 0]));
        assert_eq!(drive.state(), AlState::Op);
        drive.tick(151_000_000);
        assert_eq!(drive.state(), AlState::SafeOp);
        assert_eq!(drive.esc.register16(reg::AL_STATUS), 0x14);
        assert_eq!(drive.esc.register16(reg::AL_STATUS_CODE), AlStatusCode::SyncManagerWatchdog.code());
        assert!(
            drive
                .take_events()
                .contains(&SubDeviceEvent::Error { state: AlState::SafeOp, code: AlStatusCode::SyncManagerWatchdog })
        );
    }

    #[test]
    fn a_sub_device_told_to_refuse_op_stays_in_safeop_with_the_code() {
        let mut drive = drive();
        configure_mailbox(&mut drive);
        request(&mut drive, 0, 0x02);
        configure_process_data(&mut drive, 6);
        request(&mut drive, 0, 0x04);
        drive.set_misbehaviour(Misbehaviour {
            refuse_op: Some(AlStatusCode::InvalidDcSyncConfiguration),
            ..Misbehaviour::default()
        });
        assert_eq!(request(&mut drive, 0, 0x08), (0x14, AlStatusCode::InvalidDcSyncConfiguration.code()));
        // Once the fault is over, an acknowledged request gets OP.
        drive.set_misbehaviour(Misbehaviour::default());
        assert_eq!(request(&mut drive, 0, 0x18), (0x08, 0));
    }

    #[test]
    fn outputs_the_application_does_not_take_let_the_watchdog_expire() {
        let mut drive = drive();
        to_op(&mut drive);
        drive.set_misbehaviour(Misbehaviour { outputs_ignored: true, ..Misbehaviour::default() });
        // Written every 10 ms, as a MainDevice does, and not taken: SAFEOP with 0x001B once
        // 100 ms have passed since the first frame in OP.
        for k in 1..=12 {
            send(&mut drive, k * 10_000_000, (0x08, 0x1100 << 16, &[0x0F, 0, 0, 0, 0, 0]));
        }
        assert_eq!(drive.state(), AlState::SafeOp);
        assert_eq!(drive.esc.register16(reg::AL_STATUS_CODE), AlStatusCode::SyncManagerWatchdog.code());
    }

    #[test]
    fn a_silent_mailbox_takes_the_request_and_never_answers() {
        let mut drive = drive();
        configure_mailbox(&mut drive);
        request(&mut drive, 0, 0x02);
        drive.set_misbehaviour(Misbehaviour { mailbox_silent: true, ..Misbehaviour::default() });
        // SDO upload of 0x1000:0.
        let mut upload = mailbox::sdo_request(1, &[0x40, 0x00, 0x10, 0, 0, 0, 0, 0]);
        upload.resize(128, 0);
        send(&mut drive, 0, (0x08, 0x1000 << 16, &upload));
        let (status, _) = send(&mut drive, 0, (0x07, u32::from(reg::SM_BASE + 5) << 16, &[0]));
        assert_eq!(status[0] & 0x08, 0, "the request was taken");
        // SyncManager 1's status: nothing to read.
        let (status, _) = send(&mut drive, 0, (0x07, u32::from(reg::SM_BASE + 8 + 5) << 16, &[0]));
        assert_eq!(status[0] & 0x08, 0, "no answer");
        drive.set_misbehaviour(Misbehaviour::default());
        assert_eq!(sdo_download(&mut drive, 0x6060, 0, &[9]), 0x60, "answers again once it is over");
    }

    #[test]
    fn with_sync0_running_outputs_take_effect_at_the_next_sync0_only() {
        let mut drive = drive();
        to_op(&mut drive);
        // SYNC0 every 1 ms from system time 10 ms (the local clock starts at 0 here).
        send(&mut drive, 0, bwr(reg::DC_START_TIME, &10_000_000u64.to_le_bytes()));
        send(&mut drive, 0, bwr(reg::DC_SYNC0_CYCLE, &1_000_000u32.to_le_bytes()));
        send(&mut drive, 0, bwr(reg::DC_ACTIVATION, &[0x03]));
        send(&mut drive, 9_000_000, (0x08, 0x1100 << 16, &[0x06, 0, 0, 0, 0, 0]));
        let state =
            |d: &mut SubDevice| crate::robot::application_as::<Cia402Drive>(d.application_mut()).unwrap().state();
        assert_eq!(state(&mut drive), cmor_protocol::cia402::State::SwitchOnDisabled, "held until SYNC0");
        drive.tick(10_000_000);
        assert_eq!(state(&mut drive), cmor_protocol::cia402::State::ReadyToSwitchOn);
        assert_eq!(drive.sync0_events(), 1);
        drive.tick(12_500_000);
        assert_eq!(drive.sync0_events(), 3);
    }

    #[test]
    fn the_drive_follows_its_controlword_in_op_and_reports_it_in_its_inputs() {
        let mut drive = drive();
        to_op(&mut drive);
        for controlword in [0x0006u16, 0x0007, 0x000F] {
            let [lo, hi] = controlword.to_le_bytes();
            send(&mut drive, 0, (0x08, 0x1100 << 16, &[lo, hi, 0xE8, 0x03, 0, 0]));
        }
        let (inputs, wkc) = send(&mut drive, 0, (0x07, 0x1180 << 16, &[0; 12]));
        assert_eq!(wkc, 1);
        assert_eq!(u16::from_le_bytes([inputs[0], inputs[1]]) & 0x6F, 0x27, "operation enabled");
        let application = crate::robot::application_as::<Cia402Drive>(drive.application_mut()).unwrap();
        assert_eq!(application.demand(), 1000);
    }
}
