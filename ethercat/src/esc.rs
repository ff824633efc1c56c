//! The ESC itself: its 64 KiB address space (registers 0x0000–0x0FFF, process RAM from
//! 0x1000), how it answers each datagram and counts it, its SII EEPROM interface, its FMMUs and
//! SyncManagers, and the events its application (the PDI side) must handle after a frame.

use std::collections::VecDeque;

use crate::command::{Access, Addressing, Command, working_counter_increment};
use crate::fmmu::Fmmu;
use crate::frame::{self, DatagramSpan};
use crate::registers as reg;
use crate::sync_manager::{SyncManager, SyncManagerDirection, SyncManagerMode};

/// FMMUs and SyncManagers this ESC has.
pub const FMMUS: usize = 8;
/// (See [`FMMUS`].)
pub const SYNC_MANAGERS: usize = 8;
/// Process RAM, in KiB.
pub const RAM_KIB: u8 = 8;
const MEMORY_LEN: usize = 0x1_0000;
const RAM_END: usize = reg::PROCESS_RAM as usize + RAM_KIB as usize * 1024;

/// What the application must handle after a frame has passed.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct EscEvents {
    /// The MainDevice wrote AL control (the value written).
    pub al_control: Option<u16>,
    /// A complete mailbox request in SyncManager 0's buffer.
    pub mailbox_request: Option<Vec<u8>>,
    /// The MainDevice completed the output SyncManager's buffer.
    pub outputs_written: bool,
}

/// Where a datagram lies among SubDevices: the ESC's port 1 is closed at the last one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChainPosition {
    /// Another SubDevice follows on port 1.
    Middle,
    /// The frame turns back here.
    Last,
}

impl ChainPosition {
    /// DL status (0x0110): PDI operational, port 0 link and communication; port 1 the same in
    /// the middle of a chain, its loop closed at the end; ports 2 and 3 closed.
    fn dl_status(self) -> u16 {
        match self {
            ChainPosition::Middle => 0x5A33,
            ChainPosition::Last => 0x5613,
        }
    }
}

/// An ESC's memory and its hardware state.
#[derive(Debug, Clone)]
pub struct Esc {
    memory: Vec<u8>,
    eeprom: Vec<u8>,
    /// Mailbox answers not yet in SyncManager 1's buffer (it held an unread one).
    answers: VecDeque<Vec<u8>>,
    /// The answer last put in SyncManager 1's buffer, for the MainDevice's repeat request.
    last_answer: Option<Vec<u8>>,
    /// The local clock at segment time 0: every ESC powers up at its own moment.
    clock_at_zero_ns: u64,
    /// When the frame being processed reached port 0, and when it comes back to port 1 from
    /// the SubDevices after this one (segment time).
    port_times_ns: [u64; 2],
}

fn put16(memory: &mut [u8], at: u16, value: u16) {
    let at = usize::from(at);
    memory[at..at + 2].copy_from_slice(&value.to_le_bytes());
}

fn get16(memory: &[u8], at: u16) -> u16 {
    let at = usize::from(at);
    u16::from_le_bytes([memory[at], memory[at + 1]])
}

/// Registers the MainDevice may write (ETG.1000.4 §6 tables); the rest are read-only or the
/// application's. Process RAM is writable except where a SyncManager the MainDevice reads lies.
fn master_writable(address: usize) -> bool {
    matches!(
        address,
        0x0010..=0x0013
            | 0x0100..=0x0103
            | 0x0120..=0x0121
            | 0x0200..=0x0201
            | 0x0300..=0x0313
            | 0x0400..=0x0401
            | 0x0410..=0x0411
            | 0x0420..=0x0421
            | 0x0500..=0x0507
            | 0x0600..=0x06FF
            | 0x0900..=0x0903
            | 0x0910..=0x0917
            | 0x0920..=0x0935
            | 0x0980..=0x0983
            | 0x0990..=0x0997
            | 0x09A0..=0x09A7
    ) || (0x0800..0x0880).contains(&address) && !matches!(address % 8, 5 | 7)
        || (usize::from(reg::PROCESS_RAM)..RAM_END).contains(&address)
}

impl Esc {
    /// A powered-up ESC in INIT holding `eeprom` (the SII image).
    pub fn new(eeprom: Vec<u8>, position: ChainPosition) -> Self {
        let mut memory = vec![0u8; MEMORY_LEN];
        memory[usize::from(reg::TYPE)] = 0x11;
        memory[usize::from(reg::FMMU_COUNT)] = FMMUS as u8;
        memory[usize::from(reg::SM_COUNT)] = SYNC_MANAGERS as u8;
        memory[usize::from(reg::RAM_SIZE)] = RAM_KIB;
        // Ports 0 and 1 MII.
        memory[usize::from(reg::PORT_DESCRIPTOR)] = 0x0F;
        // Distributed clocks with 64-bit system time (features b2, b3).
        put16(&mut memory, reg::FEATURES, 0x000C);
        // Port 0 link and communication; port 1 the same in the middle of a chain, its loop
        // closed at the end; ports 2 and 3 closed.
        put16(&mut memory, reg::DL_STATUS, position.dl_status());
        put16(&mut memory, reg::AL_STATUS, crate::al::AlState::Init.code().into());
        put16(&mut memory, reg::WATCHDOG_DIVIDER, 2498);
        put16(&mut memory, reg::SM_WATCHDOG_TIME, 1000);
        // SII: 8-byte reads, idle.
        put16(&mut memory, reg::SII_CONTROL, 0x0040);
        // The station alias from the EEPROM's word 4.
        if eeprom.len() >= 10 {
            put16(&mut memory, reg::STATION_ALIAS, u16::from_le_bytes([eeprom[8], eeprom[9]]));
        }
        Self { memory, eeprom, answers: VecDeque::new(), last_answer: None, clock_at_zero_ns: 0, port_times_ns: [0; 2] }
    }

    /// Port 1's link goes down (a cut cable behind it: the ESC closes its loop there and the
    /// frame turns back) or comes back as wired.
    pub(crate) fn set_port1_link(&mut self, up: bool, wired: ChainPosition) {
        let status = if up { wired } else { ChainPosition::Last }.dl_status();
        put16(&mut self.memory, reg::DL_STATUS, status);
    }

    /// Counts one in the error counter at `register` (0x0300–0x030B), saturating at 0xFF as
    /// an ESC's do.
    pub(crate) fn count_error(&mut self, register: u16) {
        let at = usize::from(register);
        self.memory[at] = self.memory[at].saturating_add(1);
    }

    /// Sets the local clock's reading at segment time 0.
    pub fn set_clock_at_zero(&mut self, ns: u64) {
        self.clock_at_zero_ns = ns;
    }

    /// The local clock at segment time `ns`.
    pub fn local_time_ns(&self, ns: u64) -> u64 {
        self.clock_at_zero_ns.wrapping_add(ns)
    }

    fn register64(&self, address: u16) -> u64 {
        let at = usize::from(address);
        u64::from_le_bytes(self.memory[at..at + 8].try_into().expect("8 bytes"))
    }

    fn set_register64(&mut self, address: u16, value: u64) {
        let at = usize::from(address);
        self.memory[at..at + 8].copy_from_slice(&value.to_le_bytes());
    }

    /// The system time at segment time `ns`: the local clock plus the offset the MainDevice set.
    pub fn system_time_ns(&self, ns: u64) -> u64 {
        self.local_time_ns(ns).wrapping_add(self.register64(reg::DC_SYSTEM_TIME_OFFSET))
    }

    /// SYNC0 as the MainDevice configured it: (start in system time, cycle), when active.
    pub fn sync0(&self) -> Option<(u64, u64)> {
        let activation = self.memory[usize::from(reg::DC_ACTIVATION)];
        let cycle = u64::from(u32::from_le_bytes(
            self.memory[usize::from(reg::DC_SYNC0_CYCLE)..usize::from(reg::DC_SYNC0_CYCLE) + 4].try_into().expect("4"),
        ));
        (activation & 0x03 == 0x03 && cycle > 0).then(|| (self.register64(reg::DC_START_TIME), cycle))
    }

    /// The frame about to be processed reaches port 0 at `arrival_ns` and comes back to port 1
    /// at `return_ns` (segment time): the system time register shows that moment's time, and a
    /// receive-time latch (a write to 0x0900) records them.
    pub fn frame_arrives(&mut self, arrival_ns: u64, return_ns: u64) {
        self.port_times_ns = [arrival_ns, return_ns];
        let system = self.system_time_ns(arrival_ns);
        self.set_register64(reg::DC_SYSTEM_TIME, system);
    }

    /// Bytes of memory (registers and process RAM).
    pub fn memory(&self) -> &[u8] {
        &self.memory
    }

    /// Mutable memory, for the application side (the PDI).
    pub fn memory_mut(&mut self) -> &mut [u8] {
        &mut self.memory
    }

    /// A u16 register.
    pub fn register16(&self, address: u16) -> u16 {
        get16(&self.memory, address)
    }

    /// Sets a u16 register from the application side.
    pub fn set_register16(&mut self, address: u16, value: u16) {
        put16(&mut self.memory, address, value);
    }

    /// SyncManager `n` as the MainDevice configured it.
    pub fn sync_manager(&self, n: usize) -> SyncManager {
        let at = usize::from(reg::SM_BASE) + n * usize::from(reg::SM_LEN);
        SyncManager::from_registers(&self.memory[at..at + 8])
    }

    fn sm_status_address(n: usize) -> usize {
        usize::from(reg::SM_BASE) + n * usize::from(reg::SM_LEN) + 5
    }

    fn mailbox_full(&self, n: usize) -> bool {
        self.memory[Self::sm_status_address(n)] & 0x08 != 0
    }

    fn set_mailbox_full(&mut self, n: usize, full: bool) {
        let at = Self::sm_status_address(n);
        if full {
            self.memory[at] |= 0x08;
        } else {
            self.memory[at] &= !0x08;
        }
    }

    fn fmmu(&self, n: usize) -> Fmmu {
        let at = usize::from(reg::FMMU_BASE) + n * usize::from(reg::FMMU_LEN);
        Fmmu::from_registers(&self.memory[at..at + 16])
    }

    /// Puts a mailbox answer into SyncManager 1's buffer, or queues it while the last is unread.
    pub fn answer_mailbox(&mut self, answer: Vec<u8>) {
        self.answers.push_back(answer);
        self.load_next_answer();
    }

    fn load_next_answer(&mut self) {
        let sm = self.sync_manager(1);
        if self.mailbox_full(1) || sm.len == 0 {
            return;
        }
        let Some(answer) = self.answers.pop_front() else { return };
        self.put_in_mailbox_in(&answer);
        self.last_answer = Some(answer);
    }

    /// Writes `answer` into SyncManager 1's buffer (zero-padded to its length) and marks it full.
    fn put_in_mailbox_in(&mut self, answer: &[u8]) {
        let area = self.sync_manager(1).area(MEMORY_LEN);
        self.memory[area.clone()].fill(0);
        let n = answer.len().min(area.len());
        self.memory[area.start..area.start + n].copy_from_slice(&answer[..n]);
        self.set_mailbox_full(1, true);
    }

    /// The MainDevice toggled SyncManager 1's repeat request (0x080E bit 1): it lost the last
    /// answer (a frame that did not come back). The answer goes into the buffer again and the
    /// acknowledge (0x080F bit 1) follows the request (ETG.1000.4 §6.7.3, ETG.1000.6 §5.6.1).
    fn repeat_mailbox(&mut self) {
        let request = self.memory[0x080E] & 0x02;
        if self.memory[0x080F] & 0x02 == request {
            return;
        }
        if let Some(answer) = self.last_answer.take() {
            self.put_in_mailbox_in(&answer);
            self.last_answer = Some(answer);
        }
        self.memory[0x080F] = (self.memory[0x080F] & !0x02) | request;
    }

    /// Clears mailbox state (both buffers empty, no answers waiting): on INIT.
    pub fn reset_mailbox(&mut self) {
        self.answers.clear();
        self.last_answer = None;
        self.set_mailbox_full(0, false);
        self.set_mailbox_full(1, false);
    }

    /// Passes one frame through this ESC: every datagram in turn.
    pub fn process(&mut self, frame: &mut [u8], spans: &[DatagramSpan], events: &mut EscEvents) {
        for span in spans {
            self.datagram(frame, span, events);
        }
    }

    fn datagram(&mut self, frame: &mut [u8], span: &DatagramSpan, events: &mut EscEvents) {
        let Some(command) = Command::from_code(span.header.command) else { return };
        let Some(access) = command.access() else { return };
        let header = span.header;
        // The position word as this SubDevice receives it: the ones before it counted it up.
        let at = span.address_offset();
        let adp = u16::from_le_bytes([frame[at], frame[at + 1]]);
        let station = self.register16(reg::STATION_ADDRESS);
        let alias_enabled = self.memory[usize::from(reg::DL_CONTROL) + 3] & 0x01 != 0;
        let alias = self.register16(reg::STATION_ALIAS);
        let increment = match command.addressing() {
            Addressing::None => 0,
            Addressing::Position => {
                let addressed = adp == 0;
                frame::set_adp(frame, span, adp.wrapping_add(1));
                self.physical_addressed(frame, span, access, addressed, false, events)
            }
            Addressing::Station => {
                let addressed = header.adp() == station || (alias_enabled && alias != 0 && header.adp() == alias);
                self.physical_addressed(frame, span, access, addressed, false, events)
            }
            Addressing::Broadcast => {
                frame::set_adp(frame, span, adp.wrapping_add(1));
                self.physical_addressed(frame, span, access, true, true, events)
            }
            Addressing::Logical => self.logical(frame, span, access, events),
        };
        if increment > 0 {
            frame::add_to_working_counter(frame, span, increment);
        }
    }

    /// A physical access by a SubDevice that is addressed (or, for ARMW/FRMW, one that is not:
    /// it writes). Returns the working counter's increment.
    fn physical_addressed(
        &mut self,
        frame: &mut [u8],
        span: &DatagramSpan,
        access: Access,
        addressed: bool,
        broadcast: bool,
        events: &mut EscEvents,
    ) -> u16 {
        let (read, write) = match (access, addressed) {
            (Access::ReadMultipleWrite, true) => (true, false),
            (Access::ReadMultipleWrite, false) => (false, true),
            (_, false) => return 0,
            (Access::Read, true) => (true, false),
            (Access::Write, true) => (false, true),
            (Access::ReadWrite, true) => (true, true),
        };
        let from = usize::from(span.header.ado());
        let len = span.header.len;
        let to = (from + len).min(MEMORY_LEN);
        let data = span.data();
        // Mailbox SyncManagers gate access: a full request buffer takes no write, an empty
        // answer buffer gives no read, and neither counts (MainDevices poll on the count).
        let (from16, to16) = (from as u16, to.min(0xFFFF) as u16);
        let mut read_ok = read;
        let mut write_ok = write;
        for n in 0..2 {
            let sm = self.sync_manager(n);
            if !sm.enabled || sm.mode() != SyncManagerMode::Mailbox || !sm.overlaps(from16, to16) {
                continue;
            }
            match sm.direction() {
                SyncManagerDirection::MainDeviceWrites if self.mailbox_full(n) => write_ok = false,
                SyncManagerDirection::MainDeviceReads if !self.mailbox_full(n) => read_ok = false,
                _ => {}
            }
        }
        if read_ok {
            // The datagram leaves with what memory held before this datagram's write.
            let old = self.memory[from..to].to_vec();
            if write_ok {
                let incoming = frame[data.start..data.start + (to - from)].to_vec();
                self.write(from, &incoming, events);
            }
            let out = &mut frame[data.start..data.start + (to - from)];
            if broadcast {
                out.iter_mut().zip(&old).for_each(|(o, m)| *o |= m);
            } else {
                out.copy_from_slice(&old);
            }
            self.after_read(from16, to16);
        } else if write_ok {
            let incoming = frame[data.start..data.start + (to - from)].to_vec();
            self.write(from, &incoming, events);
        }
        working_counter_increment(read_ok, write_ok)
    }

    /// The MainDevice writes `bytes` at `from`, register by register.
    fn write(&mut self, from: usize, bytes: &[u8], events: &mut EscEvents) {
        let to = from + bytes.len();
        let touched = |lo: u16, hi: u16| from < usize::from(hi) && usize::from(lo) < to;
        let mut blocked_ram = Vec::new();
        for n in 0..SYNC_MANAGERS {
            let sm = self.sync_manager(n);
            if sm.enabled && sm.direction() == SyncManagerDirection::MainDeviceReads && sm.len > 0 {
                blocked_ram.push(usize::from(sm.start)..usize::from(sm.start) + usize::from(sm.len));
            }
        }
        let system_time = usize::from(reg::DC_SYSTEM_TIME)..usize::from(reg::DC_SYSTEM_TIME) + 8;
        for (i, byte) in bytes.iter().enumerate() {
            let at = from + i;
            // A write to the system time is the reference clock's time for drift compensation,
            // not a new value (ETG.1000.4 §9.2.3); the difference goes to 0x092C.
            if master_writable(at) && !blocked_ram.iter().any(|r| r.contains(&at)) && !system_time.contains(&at) {
                self.memory[at] = *byte;
            }
        }
        if touched(reg::DC_SYSTEM_TIME, reg::DC_SYSTEM_TIME + 8) {
            let mut received = self.register64(reg::DC_SYSTEM_TIME).to_le_bytes();
            for (i, byte) in bytes.iter().enumerate() {
                if let Some(offset) = (from + i).checked_sub(system_time.start).filter(|o| *o < 8) {
                    received[offset] = *byte;
                }
            }
            let delay = u64::from(u32::from_le_bytes(
                self.memory[usize::from(reg::DC_SYSTEM_TIME_DELAY)..usize::from(reg::DC_SYSTEM_TIME_DELAY) + 4]
                    .try_into()
                    .expect("4"),
            ));
            let reference = u64::from_le_bytes(received).wrapping_add(delay) as i64;
            let own = self.register64(reg::DC_SYSTEM_TIME) as i64;
            let difference = reference.wrapping_sub(own);
            // Bit 31: the local copy is ahead; bits 0–30: |difference|, saturated.
            let magnitude = difference.unsigned_abs().min(0x7FFF_FFFF) as u32;
            let word = magnitude | if difference < 0 { 1 << 31 } else { 0 };
            self.memory[0x092C..0x0930].copy_from_slice(&word.to_le_bytes());
        }
        if touched(reg::DC_RECEIVE_TIME_PORT0, reg::DC_RECEIVE_TIME_PORT0 + 4) {
            // Latch: each open port's local receive time; the ECAT unit's at port 0 in 64 bits.
            let [arrival, back] = self.port_times_ns;
            let p0 = self.local_time_ns(arrival);
            let p1 = self.local_time_ns(back);
            let at = usize::from(reg::DC_RECEIVE_TIME_PORT0);
            self.memory[at..at + 4].copy_from_slice(&(p0 as u32).to_le_bytes());
            self.memory[at + 4..at + 8].copy_from_slice(&(p1 as u32).to_le_bytes());
            self.set_register64(reg::DC_RECEIVE_TIME_ECAT, p0);
        }
        if touched(reg::AL_CONTROL, reg::AL_CONTROL + 2) {
            events.al_control = Some(self.register16(reg::AL_CONTROL));
        }
        if touched(reg::SII_CONTROL, reg::SII_CONTROL + 2) {
            self.sii_command();
        }
        if touched(0x080E, 0x080F) {
            self.repeat_mailbox();
        }
        let (from16, to16) = (from as u16, to.min(0xFFFF) as u16);
        self.after_write(from16, to16, events);
    }

    fn after_write(&mut self, from: u16, to: u16, events: &mut EscEvents) {
        for n in 0..SYNC_MANAGERS {
            let sm = self.sync_manager(n);
            if sm.direction() != SyncManagerDirection::MainDeviceWrites || !sm.completes(from, to) {
                continue;
            }
            match sm.mode() {
                SyncManagerMode::Mailbox => {
                    self.set_mailbox_full(n, true);
                    events.mailbox_request = Some(self.memory[sm.area(MEMORY_LEN)].to_vec());
                }
                SyncManagerMode::Buffered => events.outputs_written = true,
                SyncManagerMode::Reserved => {}
            }
        }
    }

    fn after_read(&mut self, from: u16, to: u16) {
        for n in 0..SYNC_MANAGERS {
            let sm = self.sync_manager(n);
            if sm.mode() == SyncManagerMode::Mailbox
                && sm.direction() == SyncManagerDirection::MainDeviceReads
                && sm.completes(from, to)
                && self.mailbox_full(n)
            {
                self.set_mailbox_full(n, false);
                self.load_next_answer();
            }
        }
    }

    /// The application has taken the mailbox request: the MainDevice may write the next.
    pub fn mailbox_request_taken(&mut self) {
        self.set_mailbox_full(0, false);
    }

    /// SII read command: 8 bytes from the word address into the data register, at once.
    fn sii_command(&mut self) {
        let control = self.register16(reg::SII_CONTROL);
        if control & 0x0100 != 0 {
            let at = usize::from(reg::SII_ADDRESS);
            let word =
                u32::from_le_bytes([self.memory[at], self.memory[at + 1], self.memory[at + 2], self.memory[at + 3]]);
            let data_at = usize::from(reg::SII_DATA);
            for i in 0..8 {
                let byte = usize::try_from(word).ok().and_then(|w| self.eeprom.get(2 * w + i)).copied().unwrap_or(0xFF);
                self.memory[data_at + i] = byte;
            }
        }
        // Commands complete at once: idle, 8-byte reads, no error.
        put16(&mut self.memory, reg::SII_CONTROL, 0x0040);
    }

    /// A logical access through the FMMUs; returns the working counter's increment.
    fn logical(&mut self, frame: &mut [u8], span: &DatagramSpan, access: Access, events: &mut EscEvents) -> u16 {
        let address = span.header.address;
        let len = span.header.len;
        let data = span.data();
        let wants_read = matches!(access, Access::Read | Access::ReadWrite);
        let wants_write = matches!(access, Access::Write | Access::ReadWrite);
        let incoming = frame[data.clone()].to_vec();
        let (mut read_hit, mut write_hit) = (false, false);
        let mut written = (u16::MAX, 0u16);
        let mut read_range = (u16::MAX, 0u16);
        let fmmus: Vec<Fmmu> = (0..FMMUS).map(|n| self.fmmu(n)).collect();
        // Writes take the incoming bytes first; reads then replace them, as an ESC does byte
        // by byte.
        for fmmu in fmmus.iter().filter(|f| f.write && wants_write) {
            write_hit |= fmmu.overlap(address, len, |logical, physical| {
                let offset = logical - u64::from(address) * 8;
                let bit = incoming[(offset / 8) as usize] >> (offset % 8) & 1;
                let (byte, shift) = ((physical / 8) as usize, physical % 8);
                if byte < RAM_END && byte >= usize::from(reg::PROCESS_RAM) {
                    self.memory[byte] = (self.memory[byte] & !(1 << shift)) | (bit << shift);
                    written = (written.0.min(byte as u16), written.1.max(byte as u16 + 1));
                }
            });
        }
        for fmmu in fmmus.iter().filter(|f| f.read && wants_read) {
            let memory = &self.memory;
            let out = &mut frame[data.clone()];
            read_hit |= fmmu.overlap(address, len, |logical, physical| {
                let offset = logical - u64::from(address) * 8;
                let (byte, shift) = ((physical / 8) as usize, physical % 8);
                let bit = memory.get(byte).map_or(0, |b| b >> shift & 1);
                let (at, at_shift) = ((offset / 8) as usize, offset % 8);
                out[at] = (out[at] & !(1 << at_shift)) | (bit << at_shift);
                // Bits past the end of memory read as 0 and touch no SyncManager.
                if byte < MEMORY_LEN {
                    read_range = (read_range.0.min(byte as u16), read_range.1.max((byte + 1).min(0xFFFF) as u16));
                }
            });
        }
        if written.0 < written.1 {
            self.after_write(written.0, written.1, events);
        }
        if read_range.0 < read_range.1 {
            self.after_read(read_range.0, read_range.1);
        }
        let write_count = match access {
            Access::ReadWrite => 2 * u16::from(write_hit),
            _ => u16::from(write_hit),
        };
        u16::from(read_hit) + write_count
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{build, datagrams, working_counter};

    fn esc() -> Esc {
        Esc::new((0u8..=255).cycle().take(512).collect(), ChainPosition::Last)
    }

    fn run(esc: &mut Esc, datagram: (u8, u8, u32, &[u8])) -> (Vec<u8>, u16, EscEvents) {
        let mut frame = build([0x10; 6], &[datagram]);
        let spans = datagrams(&frame).unwrap();
        let mut events = EscEvents::default();
        esc.process(&mut frame, &spans, &mut events);
        let span = datagrams(&frame).unwrap()[0];
        (frame[span.data()].to_vec(), working_counter(&frame, &span), events)
    }

    #[test]
    fn an_auto_increment_read_answers_at_position_zero_and_counts_up_the_position() {
        let mut esc = esc();
        let (data, wkc, _) = run(&mut esc, (0x01, 0, 0x0000_0000, &[0, 0]));
        assert_eq!((data, wkc), (vec![0x11, 0], 1));
        // Position 0xFFFF: not this one (it is one further down the chain).
        let mut frame = build([0x10; 6], &[(0x01, 0, 0x0000_FFFF, &[0, 0])]);
        let spans = datagrams(&frame).unwrap();
        esc.process(&mut frame, &spans, &mut EscEvents::default());
        let span = datagrams(&frame).unwrap()[0];
        assert_eq!((span.header.adp(), working_counter(&frame, &span)), (0, 0));
    }

    #[test]
    fn a_station_write_counts_once_and_a_read_write_three_times() {
        let mut esc = esc();
        run(&mut esc, (0x02, 0, 0x0010_0000, &[0x01, 0x10]));
        assert_eq!(esc.register16(reg::STATION_ADDRESS), 0x1001);
        let (_, wkc, _) = run(&mut esc, (0x05, 0, 0x0200_1001, &[0x08]));
        assert_eq!(wkc, 1);
        let (data, wkc, _) = run(&mut esc, (0x06, 0, 0x0200_1001, &[0x0C]));
        assert_eq!((data, wkc), (vec![0x08], 3));
        let (_, wkc, _) = run(&mut esc, (0x04, 0, 0x0200_1002, &[0]));
        assert_eq!(wkc, 0, "another station");
    }

    #[test]
    fn a_broadcast_read_ors_into_the_data() {
        let mut esc = esc();
        let (data, wkc, _) = run(&mut esc, (0x07, 0, 0, &[0x40, 0x01]));
        assert_eq!((data, wkc), (vec![0x51, 0x01], 1));
    }

    #[test]
    fn read_only_registers_keep_their_values_when_written() {
        let mut esc = esc();
        run(&mut esc, (0x08, 0, 0x0000_0000, &[0; 16]));
        assert_eq!(esc.memory()[0], 0x11);
        run(&mut esc, (0x08, 0, 0x0130_0000, &[0x08, 0]));
        assert_eq!(esc.register16(reg::AL_STATUS), 1);
    }

    #[test]
    fn an_sii_read_puts_eight_bytes_of_the_word_address_in_the_data_register() {
        let mut esc = esc();
        // {command read, word 0x0A}
        run(&mut esc, (0x08, 0, 0x0502_0000, &[0x00, 0x01, 0x0A, 0x00, 0x00, 0x00]));
        let (data, _, _) = run(&mut esc, (0x07, 0, 0x0508_0000, &[0; 8]));
        assert_eq!(data, (20u8..28).collect::<Vec<_>>());
        assert_eq!(esc.register16(reg::SII_CONTROL), 0x0040, "idle again");
    }

    #[test]
    fn writing_al_control_is_an_event_for_the_application() {
        let mut esc = esc();
        let (_, _, events) = run(&mut esc, (0x08, 0, 0x0120_0000, &[0x12, 0x00]));
        assert_eq!(events.al_control, Some(0x12));
    }

    fn configure_mailbox(esc: &mut Esc) {
        run(esc, (0x08, 0, 0x0800_0000, &[0x00, 0x10, 0x80, 0x00, 0x26, 0x00, 0x01, 0x00]));
        run(esc, (0x08, 0, 0x0808_0000, &[0x80, 0x10, 0x80, 0x00, 0x22, 0x00, 0x01, 0x00]));
    }

    #[test]
    fn mailboxes_configured_past_the_end_of_memory_hold_only_the_bytes_that_exist() {
        let mut esc = esc();
        // SM0 at 0xFFC0 and SM1 at 0xFFF0, 128 bytes each: most of both lie beyond 0xFFFF.
        run(&mut esc, (0x08, 0, 0x0800_0000, &[0xC0, 0xFF, 0x80, 0x00, 0x26, 0x00, 0x01, 0x00]));
        run(&mut esc, (0x08, 0, 0x0808_0000, &[0xF0, 0xFF, 0x80, 0x00, 0x22, 0x00, 0x01, 0x00]));
        // A write up to the last byte of memory does not reach SM0's last byte: no request.
        let (_, _, events) = run(&mut esc, (0x08, 0, 0xFFC0_0000, &[7; 64]));
        assert_eq!(events.mailbox_request, None);
        esc.answer_mailbox(vec![9; 128]);
        assert_eq!(&esc.memory()[0xFFF0..], &[9; 16], "the answer, cut at the end of memory");
    }

    #[test]
    fn a_mailbox_write_completes_on_its_last_byte_and_a_full_mailbox_refuses_the_next() {
        let mut esc = esc();
        configure_mailbox(&mut esc);
        let (_, wkc, events) = run(&mut esc, (0x08, 0, 0x1000_0000, &[7; 128]));
        assert_eq!((wkc, events.mailbox_request.map(|r| r.len())), (1, Some(128)));
        let (_, wkc, events) = run(&mut esc, (0x08, 0, 0x1000_0000, &[8; 128]));
        assert_eq!((wkc, events.mailbox_request), (0, None), "full: not taken, not counted");
        esc.mailbox_request_taken();
        let (_, wkc, _) = run(&mut esc, (0x08, 0, 0x1000_0000, &[8; 128]));
        assert_eq!(wkc, 1);
    }

    #[test]
    fn an_answer_is_read_once_and_the_next_waits_for_it() {
        let mut esc = esc();
        configure_mailbox(&mut esc);
        let (_, wkc, _) = run(&mut esc, (0x07, 0, 0x1080_0000, &[0; 128]));
        assert_eq!(wkc, 0, "nothing to read yet");
        esc.answer_mailbox(vec![1, 2, 3]);
        esc.answer_mailbox(vec![4, 5, 6]);
        let (data, wkc, _) = run(&mut esc, (0x07, 0, 0x1080_0000, &[0; 128]));
        assert_eq!((&data[..3], wkc), (&[1, 2, 3][..], 1));
        let (data, _, _) = run(&mut esc, (0x07, 0, 0x1080_0000, &[0; 128]));
        assert_eq!(&data[..3], &[4, 5, 6]);
        let (_, wkc, _) = run(&mut esc, (0x07, 0, 0x1080_0000, &[0; 128]));
        assert_eq!(wkc, 0);
    }

    #[test]
    fn a_repeat_request_puts_the_lost_answer_back_and_is_acknowledged() {
        let mut esc = esc();
        configure_mailbox(&mut esc);
        esc.answer_mailbox(vec![1, 2, 3]);
        // Read (the frame "lost" on its way back), then ask for it again.
        run(&mut esc, (0x07, 0, 0x1080_0000, &[0; 128]));
        let (_, wkc, _) = run(&mut esc, (0x07, 0, 0x1080_0000, &[0; 128]));
        assert_eq!(wkc, 0, "empty");
        run(&mut esc, (0x08, 0, 0x080E_0000, &[0x03]));
        let (ack, _, _) = run(&mut esc, (0x07, 0, 0x080F_0000, &[0]));
        assert_eq!(ack[0] & 0x02, 0x02);
        let (data, wkc, _) = run(&mut esc, (0x07, 0, 0x1080_0000, &[0; 128]));
        assert_eq!((&data[..3], wkc), (&[1, 2, 3][..], 1));
    }

    #[test]
    fn a_logical_read_write_counts_one_for_the_read_fmmu_and_two_for_the_write_fmmu() {
        let mut esc = esc();
        // SM2 outputs at 0x1100 (6 bytes), SM3 inputs at 0x1180 (4 bytes).
        run(&mut esc, (0x08, 0, 0x0810_0000, &[0x00, 0x11, 6, 0, 0x64, 0, 1, 0]));
        run(&mut esc, (0x08, 0, 0x0818_0000, &[0x80, 0x11, 4, 0, 0x20, 0, 1, 0]));
        // FMMU0: logical 0..6 → 0x1100 write; FMMU1: logical 6..10 → 0x1180 read.
        run(&mut esc, (0x08, 0, 0x0600_0000, &[0, 0, 0, 0, 6, 0, 0, 7, 0x00, 0x11, 0, 2, 1, 0, 0, 0]));
        run(&mut esc, (0x08, 0, 0x0610_0000, &[6, 0, 0, 0, 4, 0, 0, 7, 0x80, 0x11, 0, 1, 1, 0, 0, 0]));
        esc.memory_mut()[0x1180..0x1184].copy_from_slice(&[9, 8, 7, 6]);
        let (data, wkc, events) = run(&mut esc, (0x0C, 0, 0, &[1, 2, 3, 4, 5, 6, 0, 0, 0, 0]));
        assert_eq!(wkc, 3);
        assert_eq!(data, [1, 2, 3, 4, 5, 6, 9, 8, 7, 6]);
        assert_eq!(&esc.memory()[0x1100..0x1106], &[1, 2, 3, 4, 5, 6]);
        assert!(events.outputs_written);
        // Outside every FMMU: nothing.
        let (_, wkc, _) = run(&mut esc, (0x0C, 0, 0x100, &[0; 4]));
        assert_eq!(wkc, 0);
        // The MainDevice cannot write the inputs' buffer directly.
        run(&mut esc, (0x08, 0, 0x1180_0000, &[0; 4]));
        assert_eq!(&esc.memory()[0x1180..0x1184], &[9, 8, 7, 6]);
    }
}
