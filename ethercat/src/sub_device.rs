//! A SubDevice: an ESC, its SII, its CoE dictionary and its application, with the AL state
//! machine, the process data packed from and unpacked into the dictionary by the PDO
//! assignment and mapping, and the SyncManager watchdog.

use crate::al::{AlState, AlStatusCode};
use crate::dictionary::CoeDictionary;
use crate::esc::{ChainPosition, Esc, EscEvents};
use crate::frame::DatagramSpan;
use crate::mailbox;
use crate::registers as reg;
use crate::sii::{SiiSpec, SyncManagerUse};
use crate::sync_manager::{SyncManager, SyncManagerDirection, SyncManagerMode};

/// The SubDevice's own behaviour, behind its PDI.
pub trait Application: std::any::Any + Send {
    /// Before each frame: bring the inputs in the dictionary up to date.
    fn update(&mut self, dictionary: &mut CoeDictionary, state: AlState, now_ns: u64);
    /// The MainDevice's outputs are in the dictionary (in OP).
    fn outputs(&mut self, _dictionary: &mut CoeDictionary, _now_ns: u64) {}
    /// The AL state changed (outputs are to be held safe below OP).
    fn state_changed(&mut self, _dictionary: &mut CoeDictionary, _from: AlState, _to: AlState) {}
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
        Self { esc, sii, dictionary, application, state: AlState::Init, last_outputs_ns: None, events: Vec::new() }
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

    /// Its ESC.
    pub fn esc(&self) -> &Esc {
        &self.esc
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
            if let Ok(answer) = mailbox::serve(&request, &mut self.dictionary, self.state, capacity)
                && !answer.is_empty()
            {
                self.esc.answer_mailbox(answer);
            }
        }
        if events.outputs_written {
            self.last_outputs_ns = Some(now_ns);
            if self.state == AlState::Op {
                self.unpack_outputs();
                self.application.outputs(&mut self.dictionary, now_ns);
            }
        }
    }

    /// Advances time without a frame (the watchdog runs on its own).
    pub fn tick(&mut self, now_ns: u64) {
        self.check_watchdog(now_ns);
    }

    /// Where each mapped entry of the SyncManager for `usage` lies in memory: (index, sub,
    /// byte range), as far as the SyncManager's buffer reaches.
    fn layout(&self, usage: SyncManagerUse) -> Vec<(u16, u8, std::ops::Range<usize>)> {
        let Some(n) = self.sync_manager_for(usage) else { return Vec::new() };
        let sm = self.esc.sync_manager(n);
        let mut at = usize::from(sm.start);
        let end = at + usize::from(sm.len);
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
        let since = self.last_outputs_ns.unwrap_or(now_ns);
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

    /// A SubDevice that refuses OP (a fault on the segment): from now on a request for OP is
    /// answered with SAFEOP and `code`.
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
            (SafeOp, Op) => Ok(()),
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
