//! The ESC register addresses a MainDevice reads and writes during bring-up (ETG.1000.4 §6,
//! ETG.1000.6 annex), by block.

/// Type, revision, build (u8, u8, u16).
pub const TYPE: u16 = 0x0000;
/// FMMUs supported (u8).
pub const FMMU_COUNT: u16 = 0x0004;
/// SyncManagers supported (u8).
pub const SM_COUNT: u16 = 0x0005;
/// Process RAM in KiB (u8).
pub const RAM_SIZE: u16 = 0x0006;
/// Port descriptor: 2 bits per port (u8).
pub const PORT_DESCRIPTOR: u16 = 0x0007;
/// ESC features (u16): b2 distributed clocks, b3 64-bit system time.
pub const FEATURES: u16 = 0x0008;
/// Configured station address (u16).
pub const STATION_ADDRESS: u16 = 0x0010;
/// Configured station alias (u16).
pub const STATION_ALIAS: u16 = 0x0012;
/// DL control (u32): loop control per port, b24 alias enable.
pub const DL_CONTROL: u16 = 0x0100;
/// DL status (u16): link, loop and communication per port.
pub const DL_STATUS: u16 = 0x0110;
/// AL control (u16): requested state, b4 error acknowledge.
pub const AL_CONTROL: u16 = 0x0120;
/// AL status (u16): state, b4 error indication.
pub const AL_STATUS: u16 = 0x0130;
/// AL status code (u16).
pub const AL_STATUS_CODE: u16 = 0x0134;
/// PDI control (u8).
pub const PDI_CONTROL: u16 = 0x0140;
/// RX error counters (8 bytes, 2 per port): invalid frames (u8), then RX errors (u8).
pub const RX_ERROR_COUNTERS: u16 = 0x0300;
/// Forwarded RX error counters (u8 per port): frames that came in already marked bad.
pub const FORWARDED_RX_ERROR_COUNTERS: u16 = 0x0308;
/// Watchdog divider (u16), in 40 ns units: 2498 → 100 µs.
pub const WATCHDOG_DIVIDER: u16 = 0x0400;
/// SyncManager watchdog time (u16), in watchdog-divider units.
pub const SM_WATCHDOG_TIME: u16 = 0x0420;
/// SyncManager watchdog status (u16): b0 set while the watchdog is running and not expired.
pub const SM_WATCHDOG_STATUS: u16 = 0x0440;
/// SII EEPROM configuration (u8): owner.
pub const SII_CONFIG: u16 = 0x0500;
/// SII EEPROM control/status (u16): b6 8-byte reads, b8 read command, b15 busy.
pub const SII_CONTROL: u16 = 0x0502;
/// SII EEPROM word address (u32).
pub const SII_ADDRESS: u16 = 0x0504;
/// SII EEPROM data (8 bytes).
pub const SII_DATA: u16 = 0x0508;
/// FMMU 0; FMMU n at `FMMU_BASE + 16·n`.
pub const FMMU_BASE: u16 = 0x0600;
/// Bytes per FMMU.
pub const FMMU_LEN: u16 = 16;
/// SyncManager 0; SM n at `SM_BASE + 8·n`.
pub const SM_BASE: u16 = 0x0800;
/// Bytes per SyncManager.
pub const SM_LEN: u16 = 8;
/// DC receive time of port 0 (u32), latched by a write to it.
pub const DC_RECEIVE_TIME_PORT0: u16 = 0x0900;
/// DC system time (u64).
pub const DC_SYSTEM_TIME: u16 = 0x0910;
/// DC local time at the start of the frame at port 0 (u64).
pub const DC_RECEIVE_TIME_ECAT: u16 = 0x0918;
/// DC system time offset (u64).
pub const DC_SYSTEM_TIME_OFFSET: u16 = 0x0920;
/// DC system time delay (u32).
pub const DC_SYSTEM_TIME_DELAY: u16 = 0x0928;
/// DC cyclic unit control (u8).
pub const DC_CYCLIC_UNIT_CONTROL: u16 = 0x0980;
/// DC activation (u8): b0 cyclic operation, b1 SYNC0.
pub const DC_ACTIVATION: u16 = 0x0981;
/// DC start time of cyclic operation (u64).
pub const DC_START_TIME: u16 = 0x0990;
/// DC SYNC0 cycle time (u32).
pub const DC_SYNC0_CYCLE: u16 = 0x09A0;
/// First byte of process RAM.
pub const PROCESS_RAM: u16 = 0x1000;
