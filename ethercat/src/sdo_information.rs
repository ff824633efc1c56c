//! CoE's SDO information service (ETG.1000.6 §5.6.3): what a configuration tool asks to learn a
//! SubDevice's dictionary without its ESI — the object list, each object's description and each
//! entry's.
//!
//! ```text
//! CoE header        u16: b12-15 service 8 (SDO information)
//! info header       opcode u8 (b0-6; b7 incomplete: more fragments follow) | reserved u8
//!                   | fragments left u16
//! OD list           req: list type u16 | res: list type u16 (first fragment only), index u16…
//! object desc.      req: index u16 | res: index u16, data type u16, max sub u8, object code u8,
//!                   name
//! entry desc.       req: index u16, sub u8, value info u8 | res: index u16, sub u8, value info
//!                   u8, data type u16, bit length u16, object access u16, name
//! info error        abort code u32
//! ```

use std::collections::BTreeMap;

use crate::dictionary::{CoeDictionary, CoeEntry, Writable, abort};

/// Opcodes of the service (ETG.1000.6 table 43).
mod opcode {
    pub const OD_LIST_REQUEST: u8 = 0x01;
    pub const OD_LIST_RESPONSE: u8 = 0x02;
    pub const OBJECT_DESCRIPTION_REQUEST: u8 = 0x03;
    pub const OBJECT_DESCRIPTION_RESPONSE: u8 = 0x04;
    pub const ENTRY_DESCRIPTION_REQUEST: u8 = 0x05;
    pub const ENTRY_DESCRIPTION_RESPONSE: u8 = 0x06;
    pub const INFO_ERROR: u8 = 0x07;
    /// More fragments of this answer follow.
    pub const INCOMPLETE: u8 = 0x80;
}

/// Object codes (ETG.1000.6 table 46).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjectCode {
    /// One value at sub-index 0.
    Var = 7,
    /// Sub-index 0 counts elements of one type.
    Array = 8,
    /// Sub-index 0 counts entries of their own types.
    Record = 9,
}

/// The data types of the CiA 301 records this dictionary has (ETG.1000.6 table 63).
const PDO_MAPPING_TYPE: u16 = 0x0021;
const IDENTITY_TYPE: u16 = 0x0023;

/// An object's code and data type: a single entry at sub-index 0 is a variable; the identity
/// and PDO mappings are CiA 301's records; other objects whose entries share one type are
/// arrays of it, the rest records.
fn object_kind(index: u16, entries: &[&CoeEntry]) -> (ObjectCode, u16) {
    match entries {
        [only] if only.sub == 0 => (ObjectCode::Var, only.data_type),
        _ if index == 0x1018 => (ObjectCode::Record, IDENTITY_TYPE),
        _ if (0x1600..0x1C00).contains(&index) => (ObjectCode::Record, PDO_MAPPING_TYPE),
        _ => {
            let mut elements = entries.iter().filter(|e| e.sub > 0).map(|e| e.data_type);
            let first = elements.next().unwrap_or(0);
            if elements.all(|t| t == first) { (ObjectCode::Array, first) } else { (ObjectCode::Record, 0) }
        }
    }
}

/// Object access (ETG.1000.6 table 47): readable in PREOP, SAFEOP and OP (b0-2), writable in
/// those the entry allows (b3-5), mappable into an RxPDO (b6, what the MainDevice writes) or a
/// TxPDO (b7, what it reads).
fn object_access(entry: &CoeEntry) -> u16 {
    let write = match entry.writable {
        Writable::Never => 0,
        Writable::InPreOp => 0x0008,
        Writable::Always => 0x0038,
    };
    let mapping = match (entry.pdo_mappable, entry.writable) {
        (false, _) => 0,
        (true, Writable::Never) => 0x0080,
        (true, _) => 0x0040,
    };
    0x0007 | write | mapping
}

/// The objects of OD list `list_type` (ETG.1000.6 table 44): 1 all, 2 with an entry mappable
/// into an RxPDO, 3 into a TxPDO; 4 (kept for a device replacement) and 5 (start-up
/// parameters) are not marked here and are empty.
fn od_list_indices(objects: &BTreeMap<u16, Vec<&CoeEntry>>, list_type: u16) -> Vec<u16> {
    let has =
        |bit: u16| move |(_, entries): &(&u16, &Vec<&CoeEntry>)| entries.iter().any(|e| object_access(e) & bit != 0);
    match list_type {
        1 => objects.keys().copied().collect(),
        2 => objects.iter().filter(has(0x0040)).map(|(index, _)| *index).collect(),
        3 => objects.iter().filter(has(0x0080)).map(|(index, _)| *index).collect(),
        _ => Vec::new(),
    }
}

fn info(opcode: u8, fragments_left: u16, body: &[u8]) -> Vec<u8> {
    let mut out = vec![opcode, 0];
    out.extend_from_slice(&fragments_left.to_le_bytes());
    out.extend_from_slice(body);
    out
}

fn error(code: u32) -> Vec<Vec<u8>> {
    vec![info(opcode::INFO_ERROR, 0, &code.to_le_bytes())]
}

/// Answers one SDO information request (`request`: what follows the CoE header) with the
/// service data of each answer, after the CoE header: several fragments when an object list
/// does not fit `capacity` bytes of service data.
pub fn serve(request: &[u8], dictionary: &CoeDictionary, capacity: usize) -> Vec<Vec<u8>> {
    let Some((&op, rest)) = request.split_first() else { return error(abort::COMMAND_SPECIFIER_INVALID) };
    let data = rest.get(3..).unwrap_or(&[]);
    let u16_at = |at: usize| data.get(at..at + 2).map(|b| u16::from_le_bytes([b[0], b[1]]));
    let objects = dictionary.objects();
    match op & 0x7F {
        opcode::OD_LIST_REQUEST => {
            let Some(list_type) = u16_at(0) else { return error(abort::LENGTH_MISMATCH) };
            match list_type {
                // The lengths of the five lists.
                0 => {
                    let counts: Vec<u16> = (1..=5).map(|t| od_list_indices(&objects, t).len() as u16).collect();
                    vec![info(opcode::OD_LIST_RESPONSE, 0, &[&[0, 0][..], &words(&counts)].concat())]
                }
                1..=5 => od_list(list_type, &od_list_indices(&objects, list_type), capacity),
                _ => error(abort::VALUE_RANGE),
            }
        }
        opcode::OBJECT_DESCRIPTION_REQUEST => {
            let Some(index) = u16_at(0) else { return error(abort::LENGTH_MISMATCH) };
            let Some(entries) = objects.get(&index) else { return error(abort::NO_OBJECT) };
            let (code, data_type) = object_kind(index, entries);
            let max_sub = entries.iter().map(|e| e.sub).max().unwrap_or(0);
            let name = dictionary.object_name(index);
            let mut body = Vec::new();
            body.extend_from_slice(&index.to_le_bytes());
            body.extend_from_slice(&data_type.to_le_bytes());
            body.extend_from_slice(&[max_sub, code as u8]);
            push_name(&mut body, name, capacity);
            vec![info(opcode::OBJECT_DESCRIPTION_RESPONSE, 0, &body)]
        }
        opcode::ENTRY_DESCRIPTION_REQUEST => {
            let (Some(index), Some(&sub), Some(&value_info)) = (u16_at(0), data.get(2), data.get(3)) else {
                return error(abort::LENGTH_MISMATCH);
            };
            let entry = match dictionary.entry(index, sub) {
                Ok(entry) => entry,
                Err(code) => return error(code),
            };
            // No unit, default, minimum or maximum (b3-6) in the answer, whatever was asked.
            let value_info = value_info & 0x07;
            let mut body = Vec::new();
            body.extend_from_slice(&index.to_le_bytes());
            body.extend_from_slice(&[sub, value_info]);
            body.extend_from_slice(&entry.data_type.to_le_bytes());
            body.extend_from_slice(&((entry.value.len() * 8) as u16).to_le_bytes());
            body.extend_from_slice(&object_access(entry).to_le_bytes());
            push_name(&mut body, entry.name, capacity);
            vec![info(opcode::ENTRY_DESCRIPTION_RESPONSE, 0, &body)]
        }
        _ => error(abort::COMMAND_SPECIFIER_INVALID),
    }
}

/// Appends as much of `name` as fits an answer of `capacity` bytes after its 4-byte info header:
/// MainDevices read a description from one mailbox, so a small one shortens the name.
fn push_name(body: &mut Vec<u8>, name: &str, capacity: usize) {
    let room = capacity.saturating_sub(4 + body.len());
    let mut end = name.len().min(room);
    while !name.is_char_boundary(end) {
        end -= 1;
    }
    body.extend_from_slice(&name.as_bytes()[..end]);
}

fn words(values: &[u16]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// The object list in fragments of at most `capacity` bytes of service data: the list type in
/// the first only, each but the last marked incomplete, with the fragments still to come.
fn od_list(list_type: u16, indices: &[u16], capacity: usize) -> Vec<Vec<u8>> {
    let per_fragment = (capacity.saturating_sub(4) / 2).max(2);
    let mut chunks: Vec<Vec<u8>> = Vec::new();
    let mut rest = indices;
    let first = (per_fragment - 1).min(rest.len());
    chunks.push([&list_type.to_le_bytes()[..], &words(&rest[..first])].concat());
    rest = &rest[first..];
    while !rest.is_empty() {
        let n = per_fragment.min(rest.len());
        chunks.push(words(&rest[..n]));
        rest = &rest[n..];
    }
    let total = chunks.len();
    chunks
        .into_iter()
        .enumerate()
        .map(|(k, body)| {
            let left = (total - 1 - k) as u16;
            let op = if left > 0 { opcode::OD_LIST_RESPONSE | opcode::INCOMPLETE } else { opcode::OD_LIST_RESPONSE };
            info(op, left, &body)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::drive_dictionary;

    fn request(op: u8, data: &[u8]) -> Vec<u8> {
        [&[op, 0, 0, 0][..], data].concat()
    }

    #[test]
    fn the_object_list_holds_every_index_once_in_order() {
        let dictionary = drive_dictionary(1);
        let answers = serve(&request(opcode::OD_LIST_REQUEST, &[1, 0]), &dictionary, 114);
        assert_eq!(answers.len(), 1);
        let answer = &answers[0];
        assert_eq!((answer[0], u16::from_le_bytes([answer[2], answer[3]])), (opcode::OD_LIST_RESPONSE, 0));
        assert_eq!(&answer[4..6], &[1, 0], "list type");
        let indices: Vec<u16> = answer[6..].chunks(2).map(|w| u16::from_le_bytes([w[0], w[1]])).collect();
        let expected: Vec<u16> = dictionary.objects().keys().copied().collect();
        assert_eq!(indices, expected);
        assert!(indices.contains(&0x1018) && indices.contains(&0x60FF));
    }

    #[test]
    fn the_mappable_lists_hold_what_the_pdos_may_map_each_way() {
        let dictionary = drive_dictionary(1);
        let list = |list_type: u8| {
            let answer = &serve(&request(opcode::OD_LIST_REQUEST, &[list_type, 0]), &dictionary, 114)[0];
            answer[6..].chunks(2).map(|w| u16::from_le_bytes([w[0], w[1]])).collect::<Vec<u16>>()
        };
        let (rx, tx) = (list(2), list(3));
        assert!(rx.contains(&0x6040) && rx.contains(&0x60FF) && !rx.contains(&0x6041), "{rx:x?}");
        assert!(tx.contains(&0x6041) && tx.contains(&0x606C) && !tx.contains(&0x60FF), "{tx:x?}");
        let counts = &serve(&request(opcode::OD_LIST_REQUEST, &[0, 0]), &dictionary, 114)[0];
        let counts: Vec<u16> = counts[6..].chunks(2).map(|w| u16::from_le_bytes([w[0], w[1]])).collect();
        assert_eq!(counts, [dictionary.objects().len() as u16, rx.len() as u16, tx.len() as u16, 0, 0]);
    }

    #[test]
    fn a_list_longer_than_the_mailbox_comes_in_fragments_counting_down() {
        let dictionary = drive_dictionary(1);
        let n = dictionary.objects().len();
        // Room for 4 indices a fragment (3 in the first, beside the list type).
        let answers = serve(&request(opcode::OD_LIST_REQUEST, &[1, 0]), &dictionary, 12);
        assert_eq!(answers.len(), 1 + (n - 3).div_ceil(4));
        let mut indices = Vec::new();
        for (k, answer) in answers.iter().enumerate() {
            let left = usize::from(u16::from_le_bytes([answer[2], answer[3]]));
            assert_eq!(left, answers.len() - 1 - k);
            assert_eq!(answer[0] & opcode::INCOMPLETE != 0, left > 0);
            let start = if k == 0 { 6 } else { 4 };
            indices.extend(answer[start..].chunks(2).map(|w| u16::from_le_bytes([w[0], w[1]])));
        }
        assert_eq!(indices, dictionary.objects().keys().copied().collect::<Vec<_>>());
    }

    #[test]
    fn descriptions_give_code_type_sub_indices_access_and_names() {
        let dictionary = drive_dictionary(1);
        let object = &serve(&request(opcode::OBJECT_DESCRIPTION_REQUEST, &[0x18, 0x10]), &dictionary, 114)[0];
        assert_eq!(object[0], opcode::OBJECT_DESCRIPTION_RESPONSE);
        assert_eq!(&object[4..10], &[0x18, 0x10, 0x23, 0x00, 4, ObjectCode::Record as u8]);
        assert_eq!(&object[10..], b"Identity object");
        let variable = &serve(&request(opcode::OBJECT_DESCRIPTION_REQUEST, &[0xFF, 0x60]), &dictionary, 114)[0];
        assert_eq!(&variable[6..10], &[0x04, 0x00, 0, ObjectCode::Var as u8], "INTEGER32, VAR");
        let entry = &serve(&request(opcode::ENTRY_DESCRIPTION_REQUEST, &[0xFF, 0x60, 0, 7]), &dictionary, 114)[0];
        assert_eq!(entry[0], opcode::ENTRY_DESCRIPTION_RESPONSE);
        // Index, sub, value info, INTEGER32, 32 bits, read always, written in every state,
        // RxPDO-mappable.
        assert_eq!(&entry[4..14], &[0xFF, 0x60, 0, 7, 0x04, 0, 32, 0, 0x7F, 0]);
        assert_eq!(&entry[14..], b"Target velocity");
        let assign = &serve(&request(opcode::ENTRY_DESCRIPTION_REQUEST, &[0x12, 0x1C, 1, 0]), &dictionary, 114)[0];
        assert_eq!(&assign[12..14], &[0x0F, 0], "written in PREOP only");
    }

    #[test]
    fn a_name_longer_than_the_mailbox_allows_is_shortened_to_fit() {
        let dictionary = drive_dictionary(1);
        // 24 bytes of service data: 4 of header, 6 of description, 14 of the name.
        let object = &serve(&request(opcode::OBJECT_DESCRIPTION_REQUEST, &[0x08, 0x10]), &dictionary, 24)[0];
        assert_eq!(object.len(), 24);
        assert_eq!(&object[10..], b"Manufacturer d");
        let entry = &serve(&request(opcode::ENTRY_DESCRIPTION_REQUEST, &[0x08, 0x10, 0, 0]), &dictionary, 24)[0];
        assert_eq!(&entry[14..], b"Manufactur");
    }

    #[test]
    fn what_the_dictionary_lacks_is_an_info_error_with_the_abort_code() {
        let dictionary = drive_dictionary(1);
        let missing = &serve(&request(opcode::OBJECT_DESCRIPTION_REQUEST, &[0xFF, 0x2F]), &dictionary, 114)[0];
        assert_eq!(missing[0], opcode::INFO_ERROR);
        assert_eq!(u32::from_le_bytes(missing[4..8].try_into().unwrap()), abort::NO_OBJECT);
        let no_sub = &serve(&request(opcode::ENTRY_DESCRIPTION_REQUEST, &[0x00, 0x10, 5, 0]), &dictionary, 114)[0];
        assert_eq!(u32::from_le_bytes(no_sub[4..8].try_into().unwrap()), abort::NO_SUB_INDEX);
        let unknown = &serve(&request(0x09, &[]), &dictionary, 114)[0];
        assert_eq!(u32::from_le_bytes(unknown[4..8].try_into().unwrap()), abort::COMMAND_SPECIFIER_INVALID);
        assert_eq!(serve(&[], &dictionary, 114)[0][0], opcode::INFO_ERROR, "empty");
    }
}
