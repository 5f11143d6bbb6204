//! Reading back a recording of ours: its metadata (the scenario and the protocol), its chunks
//! checked before they are decompressed, and the faults of its run; what `formation replay`
//! and `formation run --from` read.

use super::METADATA;
use anyhow::{anyhow, bail, Context, Result};
use formation_tasks::scenario::Scenario;
use std::path::Path;

/// The recorded scenario and protocol of `bytes`, refusing a recording that is cut short or
/// of another version.
pub fn metadata(path: &Path, bytes: &[u8]) -> Result<(mcap::Summary, Scenario)> {
    if !bytes.starts_with(mcap::MAGIC) {
        bail!(
            "{}: not an MCAP file (a recording is what `formation run --record FILE.mcap` writes)",
            path.display()
        );
    }
    let summary = mcap::Summary::read(bytes).ok().flatten().with_context(|| {
        format!(
            "{}: the recording has no summary: it was cut short (its run was killed or \
                 is still running) and cannot be replayed",
            path.display()
        )
    })?;
    let index = summary
        .metadata_indexes
        .iter()
        .find(|m| m.name == METADATA)
        .with_context(|| {
            format!(
                "{}: no '{METADATA}' metadata (the scenario and protocol): it was recorded by \
                 an older formation or another program; record the run again",
                path.display()
            )
        })?;
    let meta = mcap::read::metadata(bytes, index)
        .with_context(|| format!("{}: reading its metadata", path.display()))?;
    let protocol = meta.metadata.get("protocol").map(String::as_str);
    if protocol != Some(ipc_types::PROTOCOL_VERSION.to_string().as_str()) {
        bail!(
            "{}: recorded with wire protocol {}, this formation speaks {}: replay it with the \
             formation that recorded it",
            path.display(),
            protocol.unwrap_or("(none)"),
            ipc_types::PROTOCOL_VERSION
        );
    }
    let text = meta
        .metadata
        .get("scenario")
        .with_context(|| format!("{}: its metadata has no scenario", path.display()))?;
    let label = format!("{} (its scenario)", path.display());
    let scenario = Scenario::parse(text, &label, "recorded")?;
    Ok((summary, scenario))
}

/// How many messages each channel of a recording holds, by topic.
pub fn message_counts(summary: &mcap::Summary) -> std::collections::HashMap<String, u64> {
    let counts = summary.stats.as_ref().map(|s| &s.channel_message_counts);
    summary
        .channels
        .iter()
        .filter_map(|(id, c)| Some((c.topic.clone(), *counts?.get(id)?)))
        .collect()
}

/// The largest chunk a recording of ours holds when decompressed, with room to spare (the
/// writer's chunks are about 1 MiB): a damaged header claiming more is refused before it is
/// allocated.
const MAX_CHUNK: u64 = 1 << 30;

/// Calls `each(topic, data)` for every message of recording `path`, in the file's order. Every
/// chunk's data is checked against its CRC, and every record against the sizes a recording of
/// ours has, before any record in it is read: a damaged file is refused, its length fields
/// never taken at their word.
pub fn each_message(
    path: &Path,
    bytes: &[u8],
    mut each: impl FnMut(&str, &[u8]) -> Result<()>,
) -> Result<()> {
    use mcap::records::Record;
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    let damaged = |e: mcap::McapError| anyhow!("{}: the file is damaged ({e})", path.display());
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(MAX_CHUNK as usize),
    );
    let mut topics: std::collections::HashMap<u16, String> = Default::default();
    let mut rest = bytes;
    while let Some(event) = reader.next_event() {
        match event.map_err(damaged)? {
            LinearReadEvent::ReadRequest(need) => {
                let n = need.min(rest.len());
                reader.insert(n).copy_from_slice(&rest[..n]);
                reader.notify_read(n);
                rest = &rest[n..];
            }
            LinearReadEvent::Record { opcode, data } => match mcap::parse_record(opcode, data) {
                Ok(Record::Channel(c)) => {
                    topics.insert(c.id, c.topic);
                }
                Ok(Record::Message { header, data }) => {
                    let topic = topics.get(&header.channel_id).with_context(|| {
                        format!(
                            "{}: a message on channel {}, which the file never opened",
                            path.display(),
                            header.channel_id
                        )
                    })?;
                    each(topic, &data)?;
                }
                Ok(_) => {}
                Err(e) => return Err(damaged(e)),
            },
        }
    }
    Ok(())
}
