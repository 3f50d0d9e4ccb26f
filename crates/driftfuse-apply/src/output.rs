//! The output MCAP written on its own thread.
//!
//! Copying a log is mostly compression: zstd over every chunk of the output costs as much as
//! everything else apply does (reading, decoding, resampling, the model). So the writer runs on a
//! thread of its own and the read loop hands it batches: each batch is one arena of message bytes
//! with the records to write from it, in the order the read loop produced them. The file is the
//! one a single thread would write, byte for byte: one writer, one order.
//!
//! Memory stays bounded: at most [`QUEUE`] batches are in flight, each closed at about
//! [`BATCH_BYTES`]; the writer hands emptied batches back for reuse.

use std::collections::HashMap;
use std::sync::mpsc::{sync_channel, Receiver, SyncSender, TrySendError};
use std::sync::Arc;

use driftfuse_mcap::write::{ChannelId, McapFileWriter, SchemaDef, WriteError};
use driftfuse_mcap::{ChannelInfo, RawMessage};

/// Batches queued to the writer at most (and as many being filled or emptied).
pub(crate) const QUEUE: usize = 4;
/// A batch is sent once its arena holds this many bytes.
pub(crate) const BATCH_BYTES: usize = 2 << 20;
/// ... or this many records.
const BATCH_RECORDS: usize = 32 * 1024;

/// One record to write.
enum Op {
    /// A channel met while reading that the summary did not list: register it under its id.
    Channel(Arc<ChannelInfo>),
    /// An input message, copied as it is (same channel id, sequence, times, bytes).
    Copy {
        channel: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        end: usize,
    },
    /// A message on one of apply's own channels (sequence numbered by the writer).
    Derived {
        channel: ChannelId,
        log_time: u64,
        end: usize,
    },
}

#[derive(Default)]
struct Batch {
    arena: Vec<u8>,
    ops: Vec<Op>,
}

impl Batch {
    fn full(&self) -> bool {
        self.arena.len() >= BATCH_BYTES || self.ops.len() >= BATCH_RECORDS
    }
}

/// The writer thread stopped (it failed: its error comes from [`Writer::join`]).
#[derive(Debug)]
pub(crate) struct Closed;

/// The read loop's end of the writer thread.
pub(crate) struct Output {
    tx: Option<SyncSender<Batch>>,
    free: Receiver<Batch>,
    batch: Batch,
}

/// The thread's side: runs until the read loop's [`Output`] is closed or dropped.
pub(crate) struct Writer {
    w: McapFileWriter,
    ids: HashMap<u16, ChannelId>,
    rx: Receiver<Batch>,
    back: SyncSender<Batch>,
}

/// A connected pair: `Writer::run` goes to a thread, `Output` stays with the read loop.
pub(crate) fn pair(w: McapFileWriter, ids: HashMap<u16, ChannelId>) -> (Output, Writer) {
    let (tx, rx) = sync_channel(QUEUE);
    let (back, free) = sync_channel(QUEUE + 2);
    (
        Output {
            tx: Some(tx),
            free,
            batch: Batch::default(),
        },
        Writer { w, ids, rx, back },
    )
}

impl Output {
    /// Queues a copy of the input message `m`.
    pub(crate) fn copy(&mut self, m: &RawMessage<'_>) -> Result<(), Closed> {
        self.batch.arena.extend_from_slice(m.data);
        self.batch.ops.push(Op::Copy {
            channel: m.channel_id,
            sequence: m.sequence,
            log_time: m.log_time,
            publish_time: m.publish_time,
            end: self.batch.arena.len(),
        });
        self.send_if_full()
    }

    /// Queues a message of apply's own on `channel`, stamped `log_time` (= publish time).
    pub(crate) fn derived(
        &mut self,
        channel: ChannelId,
        log_time: u64,
        data: &[u8],
    ) -> Result<(), Closed> {
        self.batch.arena.extend_from_slice(data);
        self.batch.ops.push(Op::Derived {
            channel,
            log_time,
            end: self.batch.arena.len(),
        });
        self.send_if_full()
    }

    /// Queues the registration of a channel met while reading.
    pub(crate) fn channel(&mut self, c: &Arc<ChannelInfo>) -> Result<(), Closed> {
        self.batch.ops.push(Op::Channel(c.clone()));
        self.send_if_full()
    }

    fn send_if_full(&mut self) -> Result<(), Closed> {
        if self.batch.full() {
            self.send()
        } else {
            Ok(())
        }
    }

    fn send(&mut self) -> Result<(), Closed> {
        if self.batch.ops.is_empty() {
            return Ok(());
        }
        let next = self.free.try_recv().unwrap_or_default();
        let batch = std::mem::replace(&mut self.batch, next);
        match &self.tx {
            Some(tx) => tx.send(batch).map_err(|_| Closed),
            None => Err(Closed),
        }
    }

    /// Sends what is queued and tells the writer that nothing more comes.
    pub(crate) fn close(&mut self) -> Result<(), Closed> {
        let sent = self.send();
        self.tx = None;
        sent
    }
}

impl Writer {
    /// Writes every batch until the channel closes; returns the writer, to be finished (or
    /// dropped, which removes its temporary file).
    pub(crate) fn run(mut self) -> Result<McapFileWriter, WriteError> {
        while let Ok(mut batch) = self.rx.recv() {
            let mut start = 0;
            for op in batch.ops.drain(..) {
                match op {
                    Op::Channel(c) => {
                        if !self.ids.contains_key(&c.id) {
                            let id = register(&mut self.w, &c)?;
                            self.ids.insert(c.id, id);
                        }
                    }
                    Op::Copy {
                        channel,
                        sequence,
                        log_time,
                        publish_time,
                        end,
                    } => {
                        // The read loop only queues messages of channels it has seen.
                        if let Some(&id) = self.ids.get(&channel) {
                            self.w.write_with_sequence(
                                id,
                                sequence,
                                log_time,
                                publish_time,
                                &batch.arena[start..end],
                            )?;
                        }
                        start = end;
                    }
                    Op::Derived {
                        channel,
                        log_time,
                        end,
                    } => {
                        self.w
                            .write(channel, log_time, log_time, &batch.arena[start..end])?;
                        start = end;
                    }
                }
            }
            batch.arena.clear();
            match self.back.try_send(batch) {
                Ok(()) | Err(TrySendError::Full(_)) | Err(TrySendError::Disconnected(_)) => {}
            }
        }
        Ok(self.w)
    }
}

/// Registers an input channel (and its schema) under its own ids.
pub(crate) fn register(w: &mut McapFileWriter, c: &ChannelInfo) -> Result<ChannelId, WriteError> {
    let schema_id = match &c.schema {
        Some(s) => w.add_schema_with_id(
            s.id,
            SchemaDef {
                name: &s.name,
                encoding: &s.encoding,
                data: &s.data,
            },
        )?,
        None => 0,
    };
    w.add_channel_with_id(c.id, schema_id, &c.topic, &c.message_encoding, &c.metadata)
}
