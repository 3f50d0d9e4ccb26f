//! ROS 2 bags as gyro logs: the SQLite3 bags (`.db3` + `metadata.yaml`) that ROS 2 Humble, the
//! LTS most robots run, records by default, read as driftfuse signals ([`read_signals`]) or
//! copied into a self-describing MCAP ([`import_to_mcap`], `driftfuse import BAG`), so MCAP
//! stays the one canonical form and `inspect`, `apply` and Foxglove work on the copy.
//!
//! Humble's bags hold no message definitions, so the reader brings them: the bag's own
//! `message_definitions` table when a newer rosbag2 wrote one, then `.msg` files under the
//! user's message paths, then the definitions built in (builtin_interfaces, std_msgs,
//! geometry_msgs, sensor_msgs, nav_msgs; see [`DefinitionSource`]). The messages are CDR and
//! go through driftfuse-mcap's decoder ([`driftfuse_mcap::SignalCollector`]), so a bag and the
//! MCAP copied from it give the same samples, bit for bit.
//!
//! ```no_run
//! use driftfuse_mcap::{decode::DecoderRegistry, SignalSpec, TimeBase};
//! # fn main() -> Result<(), driftfuse_rosbag2::BagError> {
//! let gyro = SignalSpec {
//!     time_base: TimeBase::Field("header.stamp".into()),
//!     ..SignalSpec::new("gyro", "/imu/data", "angular_velocity.z")
//! };
//! let bag = driftfuse_rosbag2::Bag::open("rig_2024_05_01".as_ref(), &[])?;
//! let set = driftfuse_rosbag2::read_signals(&bag, &[gyro], &DecoderRegistry::builtin())?;
//! println!("{} gyro samples", set.signals[0].stats.rows);
//! # Ok(())
//! # }
//! ```

#![deny(missing_docs)]

mod bag;
mod builtin;
mod defs;
mod error;
mod inspect;
mod mcap_out;

pub use bag::{is_bag_path, Bag, BagMessage, BagTopic};
pub use defs::{DefinitionSource, Resolved};
pub use error::BagError;
pub use inspect::{inspect, BagReport, TopicReport};
pub use mcap_out::{import_to_mcap, ImportSummary, SkippedTopic, IMPORT_RECORD};

use std::sync::Arc;

use driftfuse_mcap::decode::DecoderRegistry;
use driftfuse_mcap::{
    ChannelInfo, IngestError, MessageSink, RawMessage, ReadPath, SchemaInfo, SignalCollector,
    SignalSet, SignalSpec,
};

/// The MCAP channel a topic becomes: `message_encoding` its serialization format, a `ros2msg`
/// schema named as the bag names the type, from `definition` (the topic's resolved type; `None`
/// for a topic nobody reads, which needs none).
pub(crate) fn channel_of(
    bag: &Bag,
    index: usize,
    definition: Option<Resolved>,
) -> Result<Arc<ChannelInfo>, BagError> {
    let topic = &bag.topics()[index];
    let schema = definition.map(|r| {
        Arc::new(SchemaInfo {
            id: u16::try_from(index + 1).unwrap_or(u16::MAX),
            name: topic.type_name.clone(),
            encoding: "ros2msg".into(),
            data: r.text.into_bytes(),
        })
    });
    Ok(Arc::new(ChannelInfo {
        id: u16::try_from(index).map_err(|_| BagError::NotABag {
            path: bag.path().to_path_buf(),
            why: "more than 65535 topics".into(),
        })?,
        topic: topic.name.clone(),
        message_encoding: topic.serialization_format.clone(),
        schema,
        metadata: Default::default(),
    }))
}

/// Reads `signals` from the bag in one pass over the rows of their topics: the same frames
/// (`t_ns`, `value`, sorted by time) and counts as [`driftfuse_mcap::read_signals`] gives for an
/// MCAP. Log time is the bag's receive `timestamp`; publish time is the same (rosbag2 Humble
/// stores one time); a `header.stamp` time base reads the message's own stamp.
///
/// # Errors
/// [`BagError::MissingDefinition`] for a wanted topic whose type has no definition;
/// [`BagError::Decode`] for a message that does not decode (file and row named);
/// [`BagError::Signals`] for a topic the bag lacks or a field the type lacks or that is not a
/// number; [`BagError::Sqlite`]; [`BagError::BadTimestamp`].
pub fn read_signals(
    bag: &Bag,
    signals: &[SignalSpec],
    registry: &DecoderRegistry,
) -> Result<SignalSet, BagError> {
    let wanted: Vec<usize> = (0..bag.topics().len())
        .filter(|&k| signals.iter().any(|s| s.topic == bag.topics()[k].name))
        .collect();
    let mut collector = SignalCollector::new(bag.path(), signals, registry)
        .map_err(|e| BagError::Signals(Box::new(e)))?;
    for k in 0..bag.topics().len() {
        let definition = if wanted.contains(&k) {
            Some(bag.definition(&bag.topics()[k])?)
        } else {
            None
        };
        let ch = channel_of(bag, k, definition)?;
        collector
            .channel(&ch)
            .map_err(|e| BagError::Signals(Box::new(e)))?;
        collector.expect_messages(ch.id, bag.topics()[k].messages);
    }
    bag.for_each_message(&wanted, &mut |m| {
        let raw = raw_message(bag, m)?;
        collector.message(None, &raw).map_err(|e| match e {
            IngestError::Decode { reason, .. } => BagError::Decode {
                file: bag.files()[m.file].clone(),
                row: m.row,
                topic: bag.topics()[m.topic].name.clone(),
                type_name: bag.topics()[m.topic].type_name.clone(),
                timestamp_ns: m.timestamp_ns,
                reason,
            },
            other => BagError::Signals(Box::new(other)),
        })
    })?;
    collector
        .finish(ReadPath::Streamed, None, None)
        .map_err(|e| BagError::Signals(Box::new(e)))
}

/// A bag row as the MCAP decoders see a message: the topic index is the channel id, the row
/// id the sequence and offset (what errors name).
pub(crate) fn raw_message<'a>(bag: &Bag, m: &BagMessage<'a>) -> Result<RawMessage<'a>, BagError> {
    let t = u64::try_from(m.timestamp_ns).map_err(|_| BagError::BadTimestamp {
        file: bag.files()[m.file].clone(),
        row: m.row,
        topic: bag.topics()[m.topic].name.clone(),
        timestamp_ns: m.timestamp_ns,
    })?;
    Ok(RawMessage {
        channel_id: u16::try_from(m.topic).unwrap_or(u16::MAX),
        sequence: m.row as u32,
        log_time: t,
        publish_time: t,
        data: m.data,
        record_offset: m.row.max(0) as u64,
    })
}
