//! The SII EEPROM image a MainDevice reads at 0x0500 (ETG.1000.6 §5.4, ETG.2010): identity,
//! mailbox sizes and categories, built from a SubDevice's description.
//!
//! Word layout (16-bit words, little-endian):
//!
//! ```text
//! 0x00-0x07  ESC configuration, word 7 its CRC-8 (poly 0x07, init 0xFF)
//! 0x08 vendor u32 | 0x0A product u32 | 0x0C revision u32 | 0x0E serial u32
//! 0x18 standard rx mailbox offset | 0x19 size | 0x1A tx offset | 0x1B size | 0x1C protocols
//! 0x3E size in KiBit − 1 | 0x3F version (1)
//! 0x40…      categories {type u16, length in words u16, data}, ended by 0xFFFF
//! ```

/// Mailbox protocol bit for CoE in word 0x1C.
pub const PROTOCOL_COE: u16 = 0x0004;

/// Category types.
mod category {
    pub const STRINGS: u16 = 10;
    pub const GENERAL: u16 = 30;
    pub const FMMU: u16 = 40;
    pub const SYNC_MANAGER: u16 = 41;
    pub const TX_PDO: u16 = 50;
    pub const RX_PDO: u16 = 51;
    pub const END: u16 = 0xFFFF;
}

/// What a SyncManager is for, as the SII's SyncM category says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SyncManagerUse {
    /// Mailbox, MainDevice to SubDevice.
    MailboxOut = 1,
    /// Mailbox, SubDevice to MainDevice.
    MailboxIn = 2,
    /// Process data outputs.
    Outputs = 3,
    /// Process data inputs.
    Inputs = 4,
}

/// One SyncManager as the SII describes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SyncManagerSpec {
    /// Physical start address.
    pub start: u16,
    /// Length in bytes.
    pub len: u16,
    /// Control byte (0x0800+8n+4): mode and direction.
    pub control: u8,
    /// Enabled at start.
    pub enabled: bool,
    /// Its use.
    pub usage: SyncManagerUse,
}

/// One entry of a PDO's mapping.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PdoEntry {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// Its name (goes into the string table).
    pub name: &'static str,
    /// CoE data type code (0x0006 UNSIGNED16, 0x0004 INTEGER32…).
    pub data_type: u8,
    /// Length in bits.
    pub bits: u8,
}

/// A PDO as the SII describes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PdoSpec {
    /// Its index (0x1600, 0x1A00…).
    pub index: u16,
    /// The SyncManager it is assigned to.
    pub sync_manager: u8,
    /// Its name.
    pub name: &'static str,
    /// Its entries.
    pub entries: Vec<PdoEntry>,
}

impl PdoSpec {
    /// Its length in bits.
    pub fn bits(&self) -> u32 {
        self.entries.iter().map(|e| u32::from(e.bits)).sum()
    }
}

/// Everything the SII image holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SiiSpec {
    /// Vendor ID.
    pub vendor: u32,
    /// Product code.
    pub product: u32,
    /// Revision.
    pub revision: u32,
    /// Serial number.
    pub serial: u32,
    /// The device's name (string 1; SOEM reads it as the name).
    pub name: &'static str,
    /// Standard mailbox: MainDevice→SubDevice offset and size, SubDevice→MainDevice offset and
    /// size; `None` without a mailbox.
    pub mailbox: Option<[u16; 4]>,
    /// FMMU uses: 1 outputs, 2 inputs, 3 mailbox state.
    pub fmmus: Vec<u8>,
    /// The SyncManagers.
    pub sync_managers: Vec<SyncManagerSpec>,
    /// TxPDOs (inputs).
    pub tx_pdos: Vec<PdoSpec>,
    /// RxPDOs (outputs).
    pub rx_pdos: Vec<PdoSpec>,
}

/// CRC-8 of the configuration words (ETG.1000.6 §5.4: x⁸+x²+x+1, initial 0xFF).
pub fn crc8(bytes: &[u8]) -> u8 {
    let mut crc = 0xFFu8;
    for byte in bytes {
        crc ^= byte;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 { (crc << 1) ^ 0x07 } else { crc << 1 };
        }
    }
    crc
}

/// A string table: index 0 is "no string"; equal strings share an index.
#[derive(Default)]
struct Strings(Vec<&'static str>);

impl Strings {
    fn index(&mut self, text: &'static str) -> u8 {
        if text.is_empty() {
            return 0;
        }
        match self.0.iter().position(|s| *s == text) {
            Some(i) => i as u8 + 1,
            None => {
                self.0.push(text);
                self.0.len() as u8
            }
        }
    }
}

fn push_category(words: &mut Vec<u8>, kind: u16, mut data: Vec<u8>) {
    if data.len() % 2 == 1 {
        data.push(0);
    }
    words.extend_from_slice(&kind.to_le_bytes());
    words.extend_from_slice(&((data.len() / 2) as u16).to_le_bytes());
    words.extend_from_slice(&data);
}

impl SiiSpec {
    /// The EEPROM image, in bytes (words little-endian).
    pub fn image(&self) -> Vec<u8> {
        let mut image = vec![0u8; 0x80];
        // Word 0: PDI control (none); word 7: the configuration's CRC.
        let crc = crc8(&image[..14]);
        image[14] = crc;
        let put32 = |image: &mut [u8], word: usize, value: u32| {
            image[2 * word..2 * word + 4].copy_from_slice(&value.to_le_bytes());
        };
        put32(&mut image, 0x08, self.vendor);
        put32(&mut image, 0x0A, self.product);
        put32(&mut image, 0x0C, self.revision);
        put32(&mut image, 0x0E, self.serial);
        let put16 = |image: &mut [u8], word: usize, value: u16| {
            image[2 * word..2 * word + 2].copy_from_slice(&value.to_le_bytes());
        };
        if let Some([out_offset, out_size, in_offset, in_size]) = self.mailbox {
            put16(&mut image, 0x18, out_offset);
            put16(&mut image, 0x19, out_size);
            put16(&mut image, 0x1A, in_offset);
            put16(&mut image, 0x1B, in_size);
            put16(&mut image, 0x1C, PROTOCOL_COE);
        }
        // 2 KiB of EEPROM: 16 KiBit − 1.
        put16(&mut image, 0x3E, 15);
        put16(&mut image, 0x3F, 1);

        let mut strings = Strings::default();
        let name = strings.index(self.name);
        let pdo_category = |strings: &mut Strings, pdos: &[PdoSpec]| -> Vec<u8> {
            let mut data = Vec::new();
            for pdo in pdos {
                data.extend_from_slice(&pdo.index.to_le_bytes());
                data.push(pdo.entries.len() as u8);
                data.push(pdo.sync_manager);
                data.push(0); // DC sync
                data.push(strings.index(pdo.name));
                data.extend_from_slice(&0u16.to_le_bytes());
                for entry in &pdo.entries {
                    data.extend_from_slice(&entry.index.to_le_bytes());
                    data.push(entry.sub);
                    data.push(strings.index(entry.name));
                    data.push(entry.data_type);
                    data.push(entry.bits);
                    data.extend_from_slice(&0u16.to_le_bytes());
                }
            }
            data
        };
        let tx = pdo_category(&mut strings, &self.tx_pdos);
        let rx = pdo_category(&mut strings, &self.rx_pdos);

        let mut categories = Vec::new();
        let mut string_data = vec![strings.0.len() as u8];
        for text in &strings.0 {
            string_data.push(text.len() as u8);
            string_data.extend_from_slice(text.as_bytes());
        }
        push_category(&mut categories, category::STRINGS, string_data);
        let mut general = vec![0u8; 32];
        general[2] = name; // order
        general[3] = name; // name
        general[5] = if self.mailbox.is_some() { 0x01 } else { 0 }; // CoE: SDO
        push_category(&mut categories, category::GENERAL, general);
        if !self.fmmus.is_empty() {
            push_category(&mut categories, category::FMMU, self.fmmus.clone());
        }
        if !self.sync_managers.is_empty() {
            let mut data = Vec::new();
            for sm in &self.sync_managers {
                data.extend_from_slice(&sm.start.to_le_bytes());
                data.extend_from_slice(&sm.len.to_le_bytes());
                data.push(sm.control);
                data.push(0);
                data.push(u8::from(sm.enabled));
                data.push(sm.usage as u8);
            }
            push_category(&mut categories, category::SYNC_MANAGER, data);
        }
        if !tx.is_empty() {
            push_category(&mut categories, category::TX_PDO, tx);
        }
        if !rx.is_empty() {
            push_category(&mut categories, category::RX_PDO, rx);
        }
        categories.extend_from_slice(&category::END.to_le_bytes());
        image.extend_from_slice(&categories);
        image
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> SiiSpec {
        SiiSpec {
            vendor: 0,
            product: 0x402,
            revision: 3,
            serial: 7,
            name: "CMo-R wheel drive",
            mailbox: Some([0x1000, 128, 0x1080, 128]),
            fmmus: vec![1, 2],
            sync_managers: vec![SyncManagerSpec {
                start: 0x1000,
                len: 128,
                control: 0x26,
                enabled: true,
                usage: SyncManagerUse::MailboxOut,
            }],
            tx_pdos: vec![PdoSpec {
                index: 0x1A00,
                sync_manager: 3,
                name: "inputs",
                entries: vec![PdoEntry { index: 0x6041, sub: 0, name: "Statusword", data_type: 6, bits: 16 }],
            }],
            rx_pdos: vec![],
        }
    }

    fn word(image: &[u8], word: usize) -> u16 {
        u16::from_le_bytes([image[2 * word], image[2 * word + 1]])
    }

    #[test]
    fn identity_and_mailbox_are_where_masters_read_them() {
        let image = spec().image();
        assert_eq!(word(&image, 0x0A), 0x402);
        assert_eq!(word(&image, 0x0C), 3);
        assert_eq!(word(&image, 0x0E), 7);
        assert_eq!((word(&image, 0x18), word(&image, 0x19), word(&image, 0x1C)), (0x1000, 128, PROTOCOL_COE));
    }

    #[test]
    fn categories_start_at_word_0x40_with_the_strings_and_end_with_0xffff() {
        let image = spec().image();
        assert_eq!(word(&image, 0x40), 10);
        let len = usize::from(word(&image, 0x41));
        let strings = &image[0x84..0x84 + 2 * len];
        assert_eq!(strings[0], 3, "name, PDO name, entry name");
        assert_eq!(&strings[2..2 + usize::from(strings[1])], b"CMo-R wheel drive");
        // Walk the categories to the end marker.
        let mut at = 0x40;
        let mut kinds = Vec::new();
        while word(&image, at) != 0xFFFF {
            kinds.push(word(&image, at));
            at += 2 + usize::from(word(&image, at + 1));
        }
        assert_eq!(kinds, [10, 30, 40, 41, 50]);
    }
}
