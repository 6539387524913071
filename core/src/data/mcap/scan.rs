//! A careful linear scan of an MCAP byte slice: schemas, channels and messages, nothing else.
//!
//! Built on `mcap`'s sans-io [`LinearReader`] (which bounds record lengths, checks chunk, data and
//! summary CRCs and decompresses chunks), with our own bounds-checked parsing of the three
//! record kinds we need, so that a corrupt length field in a file can neither panic nor make us
//! reserve gigabytes. All other records (indexes, statistics, attachments, metadata) are skipped.

use std::collections::HashMap;
use std::sync::Arc;

use mcap::records::op;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use crate::error::{Error, McapError, Result};

/// Converts an `mcap` error into ours (kept as the source).
pub(crate) fn mcap_error(e: mcap::McapError) -> Error {
    Error::Mcap(McapError::Library(e))
}

/// A malformed-record error.
pub(crate) fn malformed(msg: String) -> Error {
    Error::Mcap(McapError::Malformed(msg))
}

/// Largest record (or decompressed chunk record) accepted: 256 MiB. A ReGen step message is
/// a few hundred KiB at the usual resolutions (a base64 224x224 image), so this only rejects
/// corrupt lengths before anything that large is buffered.
pub const MAX_RECORD_BYTES: usize = 256 << 20;

/// A schema as declared in the file.
#[derive(Debug, PartialEq, Eq)]
pub(crate) struct SchemaInfo {
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

/// A channel as declared in the file.
#[derive(Debug, PartialEq, Eq)]
pub(crate) struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub schema: Option<Arc<SchemaInfo>>,
}

/// The header fields of one message.
#[derive(Clone, Copy, Debug)]
pub(crate) struct MessageInfo {
    pub sequence: u32,
    pub log_time: u64,
}

/// A little-endian cursor over one record body that never reads out of bounds.
struct Body<'a> {
    buf: &'a [u8],
    what: &'static str,
}

impl<'a> Body<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if n > self.buf.len() {
            return Err(malformed(format!("{} record is truncated", self.what)));
        }
        let (head, rest) = self.buf.split_at(n);
        self.buf = rest;
        Ok(head)
    }
    fn array<const N: usize>(&mut self) -> Result<[u8; N]> {
        let mut out = [0u8; N];
        out.copy_from_slice(self.take(N)?);
        Ok(out)
    }
    fn u16(&mut self) -> Result<u16> {
        Ok(u16::from_le_bytes(self.array()?))
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.array()?))
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.array()?))
    }
    fn bytes32(&mut self) -> Result<&'a [u8]> {
        let len = self.u32()? as usize;
        self.take(len)
    }
    fn string(&mut self) -> Result<String> {
        let what = self.what;
        let raw = self.bytes32()?;
        String::from_utf8(raw.to_vec())
            .map_err(|_| malformed(format!("{what} record has a non-UTF-8 string")))
    }
}

/// Linked schemas and channels, checked as the file declares them.
#[derive(Default)]
struct Registry {
    schemas: HashMap<u16, Arc<SchemaInfo>>,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    /// Channel ids in first-declaration order.
    order: Vec<u16>,
}

impl Registry {
    fn add_schema(&mut self, body: &[u8]) -> Result<()> {
        let mut b = Body { buf: body, what: "schema" };
        let id = b.u16()?;
        let name = b.string()?;
        let encoding = b.string()?;
        let data = b.bytes32()?.to_vec();
        if id == 0 {
            return Err(malformed("schema record with id 0".into()));
        }
        let schema = SchemaInfo { name, encoding, data };
        match self.schemas.get(&id) {
            Some(old) if **old != schema => {
                Err(malformed(format!("schema {id} (`{}`) is declared twice, differently", schema.name)))
            }
            Some(_) => Ok(()),
            None => {
                self.schemas.insert(id, Arc::new(schema));
                Ok(())
            }
        }
    }

    fn add_channel(&mut self, body: &[u8]) -> Result<()> {
        let mut b = Body { buf: body, what: "channel" };
        let id = b.u16()?;
        let schema_id = b.u16()?;
        let topic = b.string()?;
        let message_encoding = b.string()?;
        // Metadata (a byte-length-prefixed string map) is not needed; just check it fits.
        b.bytes32()?;
        let schema =
            match schema_id {
                0 => None,
                sid => Some(self.schemas.get(&sid).cloned().ok_or_else(|| {
                    malformed(format!("channel `{topic}` refers to undeclared schema {sid}"))
                })?),
            };
        let channel = ChannelInfo { id, topic, message_encoding, schema };
        match self.channels.get(&id) {
            Some(old) if **old != channel => {
                Err(malformed(format!("channel {id} (`{}`) is declared twice, differently", channel.topic)))
            }
            Some(_) => Ok(()),
            None => {
                self.channels.insert(id, Arc::new(channel));
                self.order.push(id);
                Ok(())
            }
        }
    }
}

/// Scans every record of `bytes` in file order, calling `on_message` for each message with its
/// (already declared) channel. Returns all channels in declaration order.
pub(crate) fn scan(
    bytes: &[u8],
    mut on_message: impl FnMut(&ChannelInfo, MessageInfo, &[u8]) -> Result<()>,
) -> Result<Vec<Arc<ChannelInfo>>> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(Error::Mcap(McapError::NotMcap));
    }
    check_uncompressed_chunks(bytes)?;
    let options = LinearReaderOptions::default()
        .with_validate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_check_finishes_after_end_magic(true)
        .with_record_length_limit(MAX_RECORD_BYTES);
    let mut reader = LinearReader::new_with_options(options);
    let mut registry = Registry::default();
    let mut remaining = bytes;
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| describe_error(e, remaining.is_empty()))? {
            LinearReadEvent::ReadRequest(need) => {
                // `need` is a hint; zero would read as end-of-file, so offer some bytes instead.
                let n = if need == 0 { 1 << 16 } else { need }.min(remaining.len());
                reader.insert(n).copy_from_slice(&remaining[..n]);
                reader.notify_read(n);
                remaining = &remaining[n..];
            }
            LinearReadEvent::Record { opcode, data } => match opcode {
                op::SCHEMA => registry.add_schema(data)?,
                op::CHANNEL => registry.add_channel(data)?,
                op::MESSAGE => {
                    let mut b = Body { buf: data, what: "message" };
                    let channel_id = b.u16()?;
                    let sequence = b.u32()?;
                    let log_time = b.u64()?;
                    let _publish_time = b.u64()?;
                    let channel = registry
                        .channels
                        .get(&channel_id)
                        .ok_or_else(|| malformed(format!("message on undeclared channel {channel_id}")))?;
                    on_message(channel, MessageInfo { sequence, log_time }, b.buf)?;
                }
                _ => {}
            },
        }
    }
    Ok(registry.order.iter().filter_map(|id| registry.channels.get(id).cloned()).collect())
}

/// Checks that every record inside an uncompressed chunk fits in the chunk. The `mcap` crate's
/// linear reader (0.26) subtracts a record's length from what is left of its chunk without a
/// check, which overflows on such a file (a panic with overflow checks, a wrap-around without):
/// found by fuzzing (`fuzz/tests/crashes/mcap_episode_1.bin`). Compressed chunks are checked by
/// the decompressor and the chunk CRC; top-level truncation is left to the reader, which names it.
fn check_uncompressed_chunks(bytes: &[u8]) -> Result<()> {
    let u64_at = |b: &[u8], at: usize| -> Option<u64> {
        b.get(at..at.checked_add(8)?).map(|s| u64::from_le_bytes(s.try_into().expect("8 bytes")))
    };
    let u32_at = |b: &[u8], at: usize| -> Option<u32> {
        b.get(at..at.checked_add(4)?).map(|s| u32::from_le_bytes(s.try_into().expect("4 bytes")))
    };
    let mut pos = mcap::MAGIC.len();
    while let (Some(&opcode), Some(len)) = (bytes.get(pos), u64_at(bytes, pos + 1)) {
        let start = pos + 9;
        // The record as far as the file goes (the reader reports a truncation itself).
        let end = usize::try_from(len).ok().and_then(|l| start.checked_add(l));
        let body = &bytes[start.min(bytes.len())..end.unwrap_or(usize::MAX).min(bytes.len())];
        if opcode == op::CHUNK {
            // Message start/end time (16), uncompressed size (8), CRC (4), compression string,
            // records length (8), records.
            let header = u32_at(body, 28).and_then(|c| {
                let c = c as usize;
                Some((body.get(32..32 + c)?, u64_at(body, 32 + c)?, 40 + c))
            });
            if let Some((compression, declared, records_at)) = header {
                if compression.is_empty() {
                    let available = &body[records_at.min(body.len())..];
                    let mut at: u64 = 0;
                    while at < declared {
                        let overrun = || {
                            malformed(format!(
                                "chunk record at byte {pos}: a record at offset {at} overruns the chunk"
                            ))
                        };
                        if at + 9 > declared {
                            return Err(overrun());
                        }
                        let Some(inner) = u64_at(available, at as usize + 1) else { break };
                        match (at + 9).checked_add(inner) {
                            Some(next) if next <= declared => at = next,
                            _ => return Err(overrun()),
                        }
                    }
                }
            }
        }
        match end {
            Some(e) if e <= bytes.len() && opcode != op::FOOTER => pos = e,
            _ => break,
        }
    }
    Ok(())
}

/// One-line cause for a reader error, naming truncation when the input ran out.
fn describe_error(e: mcap::McapError, at_end: bool) -> Error {
    match e {
        mcap::McapError::UnexpectedEof | mcap::McapError::UnexpectedEoc if at_end => {
            Error::Mcap(McapError::Truncated)
        }
        other => mcap_error(other),
    }
}
