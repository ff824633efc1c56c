//! The EtherCAT Slave Information file (ETG.2000 ESI, XML) of the robot's SubDevices, generated
//! from the same descriptions the segment runs on (their SII and CoE dictionary), as a
//! configuration tool imports it: vendor, device types with identity, FMMUs, SyncManagers,
//! PDOs with their entries, the mailbox and CoE details, the object dictionary, the EEPROM's
//! configuration words. `docs/cmor-ethercat.xml` is checked in; a test fails when it is stale
//! (`CMOR_BLESS=1 cargo test -p cmor-ethercat esi` rewrites it).

use std::collections::BTreeMap;
use std::fmt::Write as _;

use crate::dictionary::{CoeDictionary, CoeEntry, Writable};
use crate::sii::{PdoSpec, SiiSpec, SyncManagerUse};

/// An ESI base type's name and size in bits for a CoE data type code and a value's length.
fn base_type(data_type: u16, len: usize) -> (String, usize) {
    match data_type {
        0x01 => ("BOOL".into(), 1),
        0x02 => ("SINT".into(), 8),
        0x03 => ("INT".into(), 16),
        0x04 => ("DINT".into(), 32),
        0x05 => ("USINT".into(), 8),
        0x06 => ("UINT".into(), 16),
        0x07 => ("UDINT".into(), 32),
        0x09 => (format!("STRING({len})"), 8 * len),
        _ => (format!("OCTET_STRING({len})"), 8 * len),
    }
}

fn hex(value: u32, digits: usize) -> String {
    format!("#x{value:0digits$X}")
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

fn hex_bytes(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02X}")).collect()
}

/// An entry's `<Flags>`: its access, and whether a PDO may map it (R: into an RxPDO, the
/// MainDevice's outputs; T: into a TxPDO).
fn flags(entry: &CoeEntry) -> String {
    let access = match entry.writable {
        Writable::Never => "ro",
        Writable::InPreOp | Writable::Always => "rw",
    };
    let mapping = match (entry.pdo_mappable, entry.writable) {
        (false, _) => "",
        (true, Writable::Never) => "<PdoMapping>T</PdoMapping>",
        (true, _) => "<PdoMapping>R</PdoMapping>",
    };
    format!("<Flags><Access>{access}</Access>{mapping}</Flags>")
}

fn pdo(out: &mut String, tag: &str, pdo: &PdoSpec) {
    let _ = writeln!(out, "        <{tag} Fixed=\"0\" Mandatory=\"1\" Sm=\"{}\">", pdo.sync_manager);
    let _ = writeln!(out, "          <Index>{}</Index>", hex(u32::from(pdo.index), 4));
    let _ = writeln!(out, "          <Name>{}</Name>", escape(pdo.name));
    for entry in &pdo.entries {
        let (type_name, _) = base_type(u16::from(entry.data_type), usize::from(entry.bits) / 8);
        let _ = writeln!(out, "          <Entry>");
        let _ = writeln!(out, "            <Index>{}</Index>", hex(u32::from(entry.index), 4));
        let _ = writeln!(out, "            <SubIndex>{}</SubIndex>", entry.sub);
        let _ = writeln!(out, "            <BitLen>{}</BitLen>", entry.bits);
        let _ = writeln!(out, "            <Name>{}</Name>", escape(entry.name));
        let _ = writeln!(out, "            <DataType>{type_name}</DataType>");
        let _ = writeln!(out, "          </Entry>");
    }
    let _ = writeln!(out, "        </{tag}>");
}

fn dictionary_xml(out: &mut String, dictionary: &CoeDictionary) {
    let objects = dictionary.objects();
    let mut types: BTreeMap<String, usize> = BTreeMap::new();
    let mut records = String::new();
    for (index, entries) in &objects {
        for entry in entries {
            let (name, bits) = base_type(entry.data_type, entry.value.len());
            types.insert(name, bits);
        }
        if entries.len() > 1 || entries[0].sub != 0 {
            let mut offset = 0;
            let mut items = String::new();
            for entry in entries {
                let (name, bits) = base_type(entry.data_type, entry.value.len());
                let _ = writeln!(items, "            <SubItem>");
                let _ = writeln!(items, "              <SubIdx>{}</SubIdx>", entry.sub);
                let _ = writeln!(items, "              <Name>{}</Name>", escape(entry.name));
                let _ = writeln!(items, "              <Type>{name}</Type>");
                let _ = writeln!(items, "              <BitSize>{bits}</BitSize>");
                let _ = writeln!(items, "              <BitOffs>{offset}</BitOffs>");
                let _ = writeln!(items, "              {}", flags(entry));
                let _ = writeln!(items, "            </SubItem>");
                // Sub-index 0 is padded to 16 bits, as configuration tools lay records out.
                offset += if entry.sub == 0 { 16 } else { bits };
            }
            let _ = writeln!(records, "          <DataType>");
            let _ = writeln!(records, "            <Name>DT{index:04X}</Name>");
            let _ = writeln!(records, "            <BitSize>{offset}</BitSize>");
            records.push_str(&items);
            let _ = writeln!(records, "          </DataType>");
        }
    }
    let _ = writeln!(out, "        <Dictionary>");
    let _ = writeln!(out, "          <DataTypes>");
    for (name, bits) in &types {
        let _ = writeln!(out, "            <DataType><Name>{name}</Name><BitSize>{bits}</BitSize></DataType>");
    }
    out.push_str(&records.replace("\n          ", "\n            ").replacen(
        "          <DataType>",
        "            <DataType>",
        1,
    ));
    let _ = writeln!(out, "          </DataTypes>");
    let _ = writeln!(out, "          <Objects>");
    for (index, entries) in &objects {
        let record = entries.len() > 1 || entries[0].sub != 0;
        let name = dictionary.object_name(*index);
        let _ = writeln!(out, "            <Object>");
        let _ = writeln!(out, "              <Index>{}</Index>", hex(u32::from(*index), 4));
        let _ = writeln!(out, "              <Name>{}</Name>", escape(name));
        if record {
            let bits: usize =
                entries.iter().map(|e| if e.sub == 0 { 16 } else { base_type(e.data_type, e.value.len()).1 }).sum();
            let _ = writeln!(out, "              <Type>DT{index:04X}</Type>");
            let _ = writeln!(out, "              <BitSize>{bits}</BitSize>");
            let _ = writeln!(out, "              <Info>");
            for entry in entries {
                let _ = writeln!(
                    out,
                    "                <SubItem><Name>{}</Name><Info><DefaultData>{}</DefaultData></Info></SubItem>",
                    escape(entry.name),
                    hex_bytes(&entry.value)
                );
            }
            let _ = writeln!(out, "              </Info>");
        } else {
            let entry = entries[0];
            let (type_name, bits) = base_type(entry.data_type, entry.value.len());
            let _ = writeln!(out, "              <Type>{type_name}</Type>");
            let _ = writeln!(out, "              <BitSize>{bits}</BitSize>");
            let _ = writeln!(out, "              <Info><DefaultData>{}</DefaultData></Info>", hex_bytes(&entry.value));
            let _ = writeln!(out, "              {}", flags(entry));
        }
        let _ = writeln!(out, "            </Object>");
    }
    let _ = writeln!(out, "          </Objects>");
    let _ = writeln!(out, "        </Dictionary>");
}

/// The ESI of `devices` (each SII, and its dictionary where it has CoE).
pub fn esi(devices: &[(&SiiSpec, &CoeDictionary)]) -> String {
    let mut out = String::new();
    out.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    out.push_str(
        "<!-- Generated by cmor-ethercat (ethercat/src/esi.rs) from the emulated SubDevices' descriptions. -->\n",
    );
    out.push_str("<EtherCATInfo Version=\"1.6\">\n");
    let vendor = devices.first().map_or(0, |(sii, _)| sii.vendor);
    let _ = writeln!(
        out,
        "  <Vendor>\n    <Id>{}</Id>\n    <Name>cmor-hil (emulated, no ETG vendor ID)</Name>\n  </Vendor>",
        hex(vendor, 8)
    );
    out.push_str("  <Descriptions>\n    <Groups>\n      <Group>\n        <Type>CMoR</Type>\n        <Name>CMo-R climbing robot</Name>\n      </Group>\n    </Groups>\n    <Devices>\n");
    for (sii, dictionary) in devices {
        let _ = writeln!(out, "      <Device Physics=\"YY\">");
        let _ = writeln!(
            out,
            "        <Type ProductCode=\"{}\" RevisionNo=\"{}\">{}</Type>",
            hex(sii.product, 8),
            hex(sii.revision, 8),
            escape(sii.name)
        );
        let _ = writeln!(out, "        <Name>{}</Name>", escape(sii.name));
        let _ = writeln!(out, "        <GroupType>CMoR</GroupType>");
        if sii.mailbox.is_some() {
            let _ = writeln!(out, "        <Profile>");
            let _ = writeln!(out, "          <ProfileNo>{}</ProfileNo>", dictionary.value_u32(0x1000, 0) & 0xFFFF);
            let mut inner = String::new();
            dictionary_xml(&mut inner, dictionary);
            out.push_str(&inner.replace("\n        ", "\n          ").replacen(
                "        <Dictionary>",
                "          <Dictionary>",
                1,
            ));
            let _ = writeln!(out, "        </Profile>");
        }
        for usage in &sii.fmmus {
            let name = match usage {
                1 => "Outputs",
                2 => "Inputs",
                _ => "MBoxState",
            };
            let _ = writeln!(out, "        <Fmmu>{name}</Fmmu>");
        }
        for sm in &sii.sync_managers {
            let kind = match sm.usage {
                SyncManagerUse::MailboxOut => "MBoxOut",
                SyncManagerUse::MailboxIn => "MBoxIn",
                SyncManagerUse::Outputs => "Outputs",
                SyncManagerUse::Inputs => "Inputs",
            };
            let size = match sm.usage {
                SyncManagerUse::MailboxOut | SyncManagerUse::MailboxIn => {
                    format!(" MinSize=\"34\" MaxSize=\"{0}\" DefaultSize=\"{0}\"", sm.len)
                }
                _ => format!(" DefaultSize=\"{}\"", sm.len),
            };
            let _ = writeln!(
                out,
                "        <Sm{size} StartAddress=\"{}\" ControlByte=\"{}\" Enable=\"{}\">{kind}</Sm>",
                hex(u32::from(sm.start), 4),
                hex(u32::from(sm.control), 2),
                u8::from(sm.enabled)
            );
        }
        for rx in &sii.rx_pdos {
            pdo(&mut out, "RxPdo", rx);
        }
        for tx in &sii.tx_pdos {
            pdo(&mut out, "TxPdo", tx);
        }
        if sii.mailbox.is_some() {
            let _ = writeln!(
                out,
                "        <Mailbox DataLinkLayer=\"1\">\n          <CoE SdoInfo=\"0\" PdoAssign=\"1\" PdoConfig=\"1\"/>\n        </Mailbox>"
            );
        }
        let image = sii.image();
        let _ = writeln!(
            out,
            "        <Eeprom>\n          <ByteSize>2048</ByteSize>\n          <ConfigData>{}</ConfigData>\n        </Eeprom>",
            hex_bytes(&image[..16])
        );
        let _ = writeln!(out, "      </Device>");
    }
    out.push_str("    </Devices>\n  </Descriptions>\n</EtherCATInfo>\n");
    out
}

/// The ESI of the robot's four kinds of SubDevice (the gyro's where the robot carries one).
pub fn robot_esi() -> String {
    let (force_sii, force_dictionary, _) = crate::robot::force_sensor(0);
    let (pose_sii, pose_dictionary, _) = crate::robot::pose_source(0);
    let (gyro_sii, gyro_dictionary, _) = crate::robot::gyro(0);
    let drive_sii = crate::robot::drive_sii(0);
    let drive_dictionary = crate::robot::drive_dictionary(0);
    esi(&[
        (&drive_sii, &drive_dictionary),
        (&force_sii, &force_dictionary),
        (&pose_sii, &pose_dictionary),
        (&gyro_sii, &gyro_dictionary),
    ])
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

    #[test]
    fn the_checked_in_esi_is_what_the_descriptions_generate() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/cmor-ethercat.xml");
        let generated = robot_esi();
        if std::env::var_os("CMOR_BLESS").is_some() {
            std::fs::write(&path, &generated).unwrap();
        }
        let checked_in = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            checked_in == generated,
            "docs/cmor-ethercat.xml is stale: CMOR_BLESS=1 cargo test -p cmor-ethercat esi"
        );
    }

    #[test]
    fn every_device_carries_its_identity_and_every_pdo_entry() {
        let text = robot_esi();
        assert_eq!(text.matches("<Device Physics").count(), 4);
        let drive = crate::robot::drive_sii(0);
        assert!(text.contains(&format!("ProductCode=\"{}\"", hex(drive.product, 8))));
        assert!(text.contains("<Index>#x6040</Index>") && text.contains("<Index>#x1A00</Index>"));
        assert!(text.contains("<Name>DT1018</Name>"), "the identity record's data type");
        assert_eq!(text.matches("<Entry>").count(), 2 + 4 + 3 + 5 + 2);
    }
}
