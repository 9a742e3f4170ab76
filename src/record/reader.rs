//! Reading a recording, bounded, for `replay` and `export`: the file's MCAP records one by
//! one (the file is never held whole), every chunk decompressed on its own into a buffer no
//! larger than [`MAX_CHUNK`], and the messages in it handed to the caller in order.
//!
//! What it refuses ([`ReplayError::TooLarge`], one line): a record over [`MAX_CHUNK`] as
//! stored, a chunk that declares more than [`MAX_CHUNK`] uncompressed (checked from its
//! header before a byte of it is decompressed), and a chunk whose data inflates past the
//! size it declares (the decompressor's output is cut at that size, so a lying header costs
//! nothing more). Our writer closes a chunk at 1 MiB; a compression bomb (50 kB inflating to
//! 1.5 GiB) is refused at its first chunk. What it tolerates, as before: a file cut short
//! (a record running past its end: the chunk being written when the recorder was killed),
//! or damaged after some messages, gives what could be read and says where it stopped.

use mcap::records::op;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

/// Why a recording cannot be read or replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file cannot be read.
    #[error("cannot read {0}: {1}")]
    Read(String, String),
    /// Not an MCAP file, or not one of ours.
    #[error("{0}: {1}")]
    Foreign(String, String),
    /// A chunk or record past what this tool reads ([`MAX_CHUNK`]).
    #[error("{0}: {1}")]
    TooLarge(String, String),
    /// The recorded cycles cannot be a run of the controller (they go back, or leap).
    #[error("{0}")]
    Implausible(String),
    /// The configuration cannot run.
    #[error("{0}")]
    Config(String),
}

/// The largest chunk (after decompression) or record read \[bytes\]: 64 MiB, 64 times the
/// chunks our writer closes.
pub const MAX_CHUNK: u64 = 64 << 20;

/// The largest recording read \[bytes\] (in one pass, a chunk at a time; replay keeps every
/// recorded cycle's compared fields).
pub const MAX_FILE: u64 = 4 << 30;

/// What one pass over a recording read.
#[derive(Debug, Default)]
pub struct Pass {
    /// Messages handed over.
    pub messages: u64,
    /// Where reading stopped early (a file cut short or damaged), if it did.
    pub truncated: Option<String>,
}

/// Why a pass stopped at a record: the file is refused, or reading ends where it is.
enum Stop {
    Refuse(ReplayError),
    Cut(String),
}

/// The channels seen so far (id -> topic) and the caller's handler.
struct Messages<'f, F> {
    topics: HashMap<u16, String>,
    handle: &'f mut F,
    count: u64,
}

impl<F> Messages<'_, F>
where
    F: FnMut(&str, u64, &[u8]) -> Result<(), ReplayError>,
{
    /// One record outside a chunk, or inside one (`in_chunk`: where a chunk is not allowed,
    /// MCAP nests none, and one inside would keep its parent's buffer alive).
    fn record(&mut self, shown: &str, opcode: u8, body: &[u8], in_chunk: bool) -> Result<(), Stop> {
        if in_chunk && opcode == op::CHUNK {
            return Err(Stop::Cut("a chunk inside a chunk".into()));
        }
        match parse(opcode, body).map_err(Stop::Cut)? {
            Rec::Channel(id, topic) => {
                self.topics.insert(id, topic);
            }
            Rec::Message { channel, log_time, data } => {
                let Some(topic) = self.topics.get(&channel) else {
                    return Err(Stop::Cut(format!("a message on channel {channel} before its channel record")));
                };
                (self.handle)(topic, log_time, data).map_err(Stop::Refuse)?;
                self.count += 1;
            }
            Rec::Chunk(header, data) => self.chunk(shown, &header, data)?,
            Rec::Other => {}
        }
        Ok(())
    }

    /// A chunk: its declared size checked, decompressed into at most that many bytes, its
    /// records read in order.
    fn chunk(&mut self, shown: &str, header: &ChunkHeader, data: &[u8]) -> Result<(), Stop> {
        let declared = header.uncompressed_size;
        if declared > MAX_CHUNK {
            return Err(Stop::Refuse(ReplayError::TooLarge(
                shown.to_string(),
                format!(
                    "a chunk declares {declared} bytes uncompressed, over the {} MiB this tool decompresses \
                     (refused before decompressing it)",
                    MAX_CHUNK >> 20
                ),
            )));
        }
        // One byte past the declared size tells a chunk that inflates past it (room for it
        // from the start: the buffer never grows, whatever the data).
        let limit = declared + 1;
        let mut buf = Vec::with_capacity(limit as usize);
        let cut = |e: std::io::Error| Stop::Cut(format!("a {} chunk does not decompress: {e}", header.compression));
        match header.compression {
            "" => buf.extend_from_slice(&data[..data.len().min(limit as usize)]),
            "zstd" => {
                zstd::stream::read::Decoder::with_buffer(data)
                    .map_err(cut)?
                    .take(limit)
                    .read_to_end(&mut buf)
                    .map_err(cut)?;
            }
            "lz4" => {
                lz4::Decoder::new(data).map_err(cut)?.take(limit).read_to_end(&mut buf).map_err(cut)?;
            }
            other => {
                return Err(Stop::Cut(format!("a chunk compressed with {other:?}, which this tool does not read")));
            }
        }
        if buf.len() as u64 > declared {
            return Err(Stop::Refuse(ReplayError::TooLarge(
                shown.to_string(),
                format!("a chunk inflates past the {declared} bytes it declares (refused at that size)"),
            )));
        }
        let mut rest = &buf[..];
        while !rest.is_empty() {
            let Some((&opcode, tail)) = rest.split_first() else { break };
            let Some((len, tail)) = tail.split_first_chunk::<8>() else {
                return Err(Stop::Cut("a record cut short inside a chunk".into()));
            };
            let len = u64::from_le_bytes(*len);
            if len > tail.len() as u64 {
                return Err(Stop::Cut("a record longer than its chunk".into()));
            }
            let (body, tail) = tail.split_at(len as usize);
            self.record(shown, opcode, body, true)?;
            rest = tail;
        }
        Ok(())
    }
}

/// What a pass takes from a record.
enum Rec<'b> {
    /// A channel: its id and topic.
    Channel(u16, String),
    /// A message: its channel, log time [ns] and payload.
    Message { channel: u16, log_time: u64, data: &'b [u8] },
    /// A chunk: its header and its (compressed) records.
    Chunk(ChunkHeader<'b>, &'b [u8]),
    /// Any other record (skipped unread).
    Other,
}

/// What a chunk's header says.
struct ChunkHeader<'b> {
    uncompressed_size: u64,
    compression: &'b str,
}

/// The channel, message or chunk record `body` of `opcode`, read by hand within the body:
/// mcap's `parse_record` reserves a string's or a map's declared length (up to 4 GB) before
/// it reads it, so one damaged length made it allocate gigabytes. A length that runs past
/// its record ends the pass there; other records are skipped unread.
fn parse(opcode: u8, body: &[u8]) -> Result<Rec<'_>, String> {
    let name = match opcode {
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        _ => return Ok(Rec::Other),
    };
    let short = || format!("a {name} record of {} bytes cut short inside it", body.len());
    let at = |from: usize, n: usize| from.checked_add(n).and_then(|end| body.get(from..end)).ok_or_else(short);
    let u16_at = |from| at(from, 2).map(|b| u16::from_le_bytes([b[0], b[1]]));
    let u32_at = |from| at(from, 4).map(|b| u32::from_le_bytes(b.try_into().expect("4 bytes")));
    let u64_at = |from| at(from, 8).map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")));
    let length = |n: u64| usize::try_from(n).map_err(|_| short());
    match opcode {
        op::CHANNEL => {
            // id u16, schema id u16, topic (u32 length + bytes), ...
            let id = u16_at(0)?;
            let len = length(u64::from(u32_at(4)?))?;
            let topic = std::str::from_utf8(at(8, len)?).map_err(|_| "a channel's topic is not UTF-8".to_string())?;
            Ok(Rec::Channel(id, topic.to_string()))
        }
        op::MESSAGE => {
            // channel u16, sequence u32, log time u64, publish time u64, data
            let channel = u16_at(0)?;
            let log_time = u64_at(6)?;
            at(14, 8)?;
            Ok(Rec::Message { channel, log_time, data: &body[22..] })
        }
        _ => {
            // start u64, end u64, uncompressed size u64, crc u32, compression (u32 length +
            // bytes), records (u64 length + bytes)
            let uncompressed_size = u64_at(16)?;
            let len = length(u64::from(u32_at(28)?))?;
            let compression =
                std::str::from_utf8(at(32, len)?).map_err(|_| "a chunk's compression is not UTF-8".to_string())?;
            let from = 32 + len;
            let records = length(u64_at(from)?)?;
            let data = at(from + 8, records)?;
            Ok(Rec::Chunk(ChunkHeader { uncompressed_size, compression }, data))
        }
    }
}

/// Hand every message of the recording at `path` to `handle` (topic, log time \[ns\], data)
/// in file order. A handler's error ends the pass with it. The file must open, be at most
/// [`MAX_FILE`], start as an MCAP file and hold a message; past that, a file cut short or
/// damaged gives the messages before the damage and says where it stopped
/// ([`Pass::truncated`]); a chunk or record over [`MAX_CHUNK`] is [`ReplayError::TooLarge`].
pub fn messages<F>(path: &Path, handle: F) -> Result<Pass, ReplayError>
where
    F: FnMut(&str, u64, &[u8]) -> Result<(), ReplayError>,
{
    let shown = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|e| ReplayError::Read(shown.clone(), e.to_string()))?;
    let file_len = file.metadata().map_err(|e| ReplayError::Read(shown.clone(), e.to_string()))?.len();
    messages_from(file, file_len, shown, handle)
}

/// [`messages`] of a recording already in memory (the fuzz target's way in); its errors
/// call it "the recording".
pub fn messages_of_bytes<F>(bytes: &[u8], handle: F) -> Result<Pass, ReplayError>
where
    F: FnMut(&str, u64, &[u8]) -> Result<(), ReplayError>,
{
    messages_from(bytes, bytes.len() as u64, "the recording".to_string(), handle)
}

fn messages_from<R, F>(mut file: R, file_len: u64, shown: String, mut handle: F) -> Result<Pass, ReplayError>
where
    R: Read,
    F: FnMut(&str, u64, &[u8]) -> Result<(), ReplayError>,
{
    if file_len > MAX_FILE {
        return Err(ReplayError::Read(shown, format!("{file_len} bytes, over the {MAX_FILE} this tool reads")));
    }
    let options = LinearReaderOptions::default().with_emit_chunks(true).with_record_length_limit(MAX_CHUNK as usize);
    let mut reader = LinearReader::new_with_options(options);
    let mut m = Messages { topics: HashMap::new(), handle: &mut handle, count: 0 };
    let mut records = 0u64;
    let mut truncated = None;
    while let Some(event) = reader.next_event() {
        let stop = match event {
            Ok(LinearReadEvent::ReadRequest(n)) => {
                let got = file.read(reader.insert(n)).map_err(|e| ReplayError::Read(shown.clone(), e.to_string()))?;
                reader.notify_read(got);
                continue;
            }
            Ok(LinearReadEvent::Record { opcode, data }) => {
                records += 1;
                match m.record(&shown, opcode, data, false) {
                    Ok(()) => continue,
                    Err(s) => s,
                }
            }
            // Longer than the whole file: not there to read, the file was cut while it was
            // written (our writer's open chunk says u64::MAX until it is closed).
            Err(mcap::McapError::RecordTooLarge { len, .. }) if len > file_len => {
                Stop::Cut(format!("a record of {len} bytes runs past the end of the file (cut short)"))
            }
            Err(mcap::McapError::RecordTooLarge { opcode, len }) => Stop::Refuse(ReplayError::TooLarge(
                shown.clone(),
                format!(
                    "a record{} of {len} bytes, over the {} MiB this tool reads",
                    if opcode == op::CHUNK { " (a chunk)" } else { "" },
                    MAX_CHUNK >> 20
                ),
            )),
            Err(e) if records == 0 => {
                return Err(ReplayError::Foreign(shown, format!("not an MCAP file ({e})")));
            }
            Err(e) => Stop::Cut(e.to_string()),
        };
        match stop {
            Stop::Refuse(e) => return Err(e),
            Stop::Cut(why) => {
                truncated = Some(format!("after {} messages: {why}", m.count));
                break;
            }
        }
    }
    if m.count == 0 {
        let why = truncated.map_or_else(|| "no messages".to_string(), |t| t.replace("after 0 messages: ", ""));
        return Err(ReplayError::Foreign(shown, format!("not an MCAP file with messages ({why})")));
    }
    Ok(Pass { messages: m.count, truncated })
}
