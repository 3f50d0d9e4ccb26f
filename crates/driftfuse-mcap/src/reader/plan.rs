//! Planning a read: whether the summary can drive it (the indexed path) or the file must be
//! walked record by record (streamed), and which chunks the indexed path reads in which order.
//! Nothing here decodes a record; `walk.rs` does.

use super::*;

impl McapFile {
    /// The chunks the indexed path reads, in reading order: those holding a wanted channel
    /// (by the message index; an unreadable index counts as holding it) and overlapping the
    /// time bounds, by file offset or by (start time, offset).
    pub(super) fn select_chunks<'s>(
        &self,
        unique: Vec<&'s ChunkIndex>,
        wanted: &BTreeSet<u16>,
        (lo, hi): (u64, u64),
        order: Order,
    ) -> Vec<&'s ChunkIndex> {
        let buf = self.bytes();
        let mut chunks: Vec<&ChunkIndex> = unique
            .into_iter()
            .filter(|ci| {
                let has_wanted = ci.message_index_offsets.is_empty()
                    || ci.message_index_offsets.iter().any(|(id, &at)| {
                        let has = wanted.contains(id) && index_has_entries(buf, at);
                        // The probe faulted in the map around `at`: give those pages back now,
                        // or a long file's indexes would stay resident all through the read.
                        self.release_around(at);
                        has
                    });
                has_wanted && ci.message_end_time >= lo && ci.message_start_time < hi
            })
            .collect();
        match order {
            Order::File => chunks.sort_by_key(|ci| ci.chunk_start_offset),
            Order::LogTime => {
                chunks.sort_by_key(|ci| (ci.message_start_time, ci.chunk_start_offset))
            }
        }
        chunks
    }

    /// A summary fit for indexed reading, or why there is none.
    pub(super) fn indexable(&self, limit: u64) -> Result<Summary, String> {
        match self.summary(limit) {
            Err(e) => Err(format!("the summary cannot be read ({e})")),
            Ok(None) => Err("the file has no summary".into()),
            Ok(Some(s)) if s.chunk_indexes.is_empty() => Err(
                "the summary has no chunk indexes (messages outside chunks are only found by streaming)"
                    .into(),
            ),
            Ok(Some(s)) => {
                // Every channel a chunk index names must be known from the summary.
                for ci in &s.chunk_indexes {
                    if let Some(id) = ci
                        .message_index_offsets
                        .keys()
                        .find(|id| !s.channels.contains_key(id))
                    {
                        return Err(format!(
                            "the summary does not repeat channel {id}, which chunk at byte {} holds",
                            ci.chunk_start_offset
                        ));
                    }
                }
                if s.channels.is_empty() {
                    return Err("the summary repeats no channels".into());
                }
                if let Some(reason) = self.unindexed_messages(&s) {
                    return Err(reason);
                }
                Ok(s)
            }
        }
    }

    /// Why the indexed path could miss messages, or `None` when it cannot.
    ///
    /// The indexed path reads only the chunks the summary lists, so a Message record stored
    /// outside every chunk would be dropped. Statistics counts cannot rule that out (they are
    /// optional and may be wrong), so the rule is structural: walk the top-level record framing
    /// of the data section, from the header to the Data End record (or the summary start),
    /// jumping over each listed chunk by its indexed length and over every other record by its
    /// length prefix. Only one 9-byte record header is read per record and no chunk is
    /// decompressed. Any top-level Message record, or framing that cannot be walked (damage:
    /// then none can be ruled out), makes the read stream instead.
    fn unindexed_messages(&self, s: &Summary) -> Option<String> {
        let reason = self.walk_data_section(s);
        // The walk touched a record header every few hundred KiB of the file: none of it is
        // needed until the read proper, so none of it stays resident.
        self.release_range(0, u64::MAX);
        reason
    }

    fn walk_data_section(&self, s: &Summary) -> Option<String> {
        let buf = self.bytes();
        let chunks: BTreeMap<u64, u64> = s
            .chunk_indexes
            .iter()
            .map(|ci| (ci.chunk_start_offset, ci.chunk_length))
            .collect();
        let data_end = self
            .summary_start()
            .filter(|&at| at > 0)
            .map_or(buf.len(), |at| usize::try_from(at).unwrap_or(usize::MAX))
            .min(buf.len());
        let cannot_walk = |pos: usize| {
            format!(
                "the data section's record framing cannot be walked at byte {pos} (damaged), \
                 so messages outside chunks cannot be ruled out"
            )
        };
        let mut pos = MAGIC.len();
        let mut released = 0;
        while pos < data_end {
            self.release(pos, &mut released);
            if let Some(&len) = chunks.get(&(pos as u64)) {
                match usize::try_from(len)
                    .ok()
                    .filter(|&l| l >= 9)
                    .and_then(|l| pos.checked_add(l))
                    .filter(|&e| e <= data_end)
                {
                    Some(end) => {
                        pos = end;
                        continue;
                    }
                    None => return Some(cannot_walk(pos)),
                }
            }
            let Some((opcode, _, end)) = frame(buf, pos).filter(|&(_, _, e)| e <= data_end) else {
                return Some(cannot_walk(pos));
            };
            match opcode {
                op::MESSAGE => {
                    return Some(format!(
                        "the data section holds a message record outside chunks (at byte {pos}), \
                         which only streaming reads"
                    ))
                }
                op::DATA_END | op::FOOTER => return None,
                _ => pos = end,
            }
        }
        None
    }
}

/// Whether the MessageIndex record at `offset` lists any message (writers such as Go's emit an
/// empty index for every known channel). Unreadable: assume it does.
fn index_has_entries(buf: &[u8], offset: u64) -> bool {
    let Ok(pos) = usize::try_from(offset) else {
        return true;
    };
    match frame(buf, pos) {
        // Body: channel_id u16, then the byte length (u32) of the (timestamp, offset) pairs.
        Some((op::MESSAGE_INDEX, body, _)) if body.len() >= 6 => body[2..6] != [0, 0, 0, 0],
        _ => true,
    }
}

type ChunkIndex = mcap::records::ChunkIndex;

/// The summary's chunk indexes, each chunk once (a chunk listed twice, in a corrupt or odd
/// summary, is read once), by file offset.
pub(super) fn unique_chunks(summary: &Summary) -> Vec<&ChunkIndex> {
    let mut unique: Vec<&ChunkIndex> = summary.chunk_indexes.iter().collect();
    unique.sort_by_key(|ci| ci.chunk_start_offset);
    unique.dedup_by_key(|ci| ci.chunk_start_offset);
    unique
}

/// How `chunks` (in reading order) are read: as ranges `i..j` read and delivered together. In
/// file order, every chunk alone. In log-time order, chunks whose log-time ranges overlap are
/// one group, sorted and delivered at once. A chunk starting exactly where the group ends joins
/// it only if it lies earlier in the file than one of the group's chunks (ties are delivered in
/// file order); otherwise delivering the group first already gives that order. Without this,
/// writers that cut chunks between two messages of the same time would chain every chunk of
/// the file into one group, held in memory at once.
pub(super) fn groups(chunks: &[&ChunkIndex], order: Order) -> Vec<(usize, usize)> {
    if order == Order::File {
        return (0..chunks.len()).map(|i| (i, i + 1)).collect();
    }
    let mut out = Vec::new();
    let mut i = 0;
    while i < chunks.len() {
        let mut j = i + 1;
        let mut group_end = chunks[i].message_end_time;
        let mut group_last_offset = chunks[i].chunk_start_offset;
        while j < chunks.len()
            && (chunks[j].message_start_time < group_end
                || (chunks[j].message_start_time == group_end
                    && chunks[j].chunk_start_offset < group_last_offset))
        {
            group_end = group_end.max(chunks[j].message_end_time);
            group_last_offset = group_last_offset.max(chunks[j].chunk_start_offset);
            j += 1;
        }
        out.push((i, j));
        i = j;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ci(start: u64, end: u64, offset: u64) -> ChunkIndex {
        ChunkIndex {
            message_start_time: start,
            message_end_time: end,
            chunk_start_offset: offset,
            chunk_length: 10,
            message_index_offsets: BTreeMap::new(),
            message_index_length: 0,
            compression: String::new(),
            compressed_size: 10,
            uncompressed_size: 10,
        }
    }

    #[test]
    fn groups_join_on_overlap_and_on_ties_only_when_file_order_needs_it() {
        // Touching in time, later in the file: delivering the first alone keeps file order.
        let touching = [ci(0, 10, 100), ci(10, 20, 200), ci(20, 30, 300)];
        let refs: Vec<&ChunkIndex> = touching.iter().collect();
        assert_eq!(groups(&refs, Order::LogTime), vec![(0, 1), (1, 2), (2, 3)]);
        // Touching, but earlier in the file: its tie must come first, so it joins.
        let earlier = [ci(0, 10, 300), ci(10, 20, 100)];
        let refs: Vec<&ChunkIndex> = earlier.iter().collect();
        assert_eq!(groups(&refs, Order::LogTime), vec![(0, 2)]);
        // Overlapping ranges chain into one group; a later disjoint one stands alone.
        let overlap = [
            ci(0, 10, 100),
            ci(5, 15, 200),
            ci(12, 20, 300),
            ci(30, 40, 400),
        ];
        let refs: Vec<&ChunkIndex> = overlap.iter().collect();
        assert_eq!(groups(&refs, Order::LogTime), vec![(0, 3), (3, 4)]);
        assert_eq!(groups(&refs, Order::File).len(), 4);
    }
}
