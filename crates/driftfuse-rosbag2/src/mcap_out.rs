//! A bag copied into one MCAP file: the form `ros2 bag convert` to MCAP gives (profile `ros2`,
//! a `cdr` channel per topic with its `ros2msg` schema), written with the definitions this
//! crate resolves, so a Humble bag's copy is self-describing where the bag is not.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use driftfuse_mcap::write::{McapFileWriter, SchemaDef, WriterOptions};

use crate::{raw_message, Bag, BagError};

/// The metadata record [`import_to_mcap`] writes: where the copy came from.
pub const IMPORT_RECORD: &str = "driftfuse.rosbag2";

/// A topic left out of the copy.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SkippedTopic {
    /// The topic.
    pub topic: String,
    /// Its type.
    pub type_name: String,
    /// Why (the missing definition, in words).
    pub reason: String,
}

/// What [`import_to_mcap`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImportSummary {
    /// The MCAP written.
    pub out: PathBuf,
    /// `(topic, type, messages)` of every topic copied.
    pub topics: Vec<(String, String, u64)>,
    /// Topics without a definition, not copied (supply their `.msg` to copy them).
    pub skipped: Vec<SkippedTopic>,
}

/// Copies the bag into `out`: every topic whose type resolves, every message in receive-time
/// order per file, log and publish time the bag's timestamp; channel metadata keeps each
/// topic's `offered_qos_profiles` (as rosbag2's MCAP storage does); a `driftfuse.rosbag2`
/// metadata record names the source files and ROS distribution. Topics whose type has no
/// definition are left out and listed, unless `strict`, when that is an error. The file
/// appears at `out` only once complete.
///
/// # Errors
/// [`BagError::MissingDefinition`] under `strict`; [`BagError::NoDefinitions`] when no topic can be
/// copied; reading ([`BagError::Sqlite`], [`BagError::BadTimestamp`]) and writing
/// ([`BagError::Write`]).
pub fn import_to_mcap(bag: &Bag, out: &Path, strict: bool) -> Result<ImportSummary, BagError> {
    let write_err = |source| BagError::Write {
        path: out.to_path_buf(),
        source: Box::new(source),
    };
    let options = WriterOptions {
        profile: "ros2".into(),
        ..WriterOptions::default()
    };
    let mut channels = BTreeMap::new();
    let mut skipped = Vec::new();
    let mut plan = Vec::new();
    for (k, t) in bag.topics().iter().enumerate() {
        match bag.definition(t) {
            Ok(r) => plan.push((k, r)),
            Err(e) if !strict && matches!(e, BagError::MissingDefinition { .. }) => {
                skipped.push(SkippedTopic {
                    topic: t.name.clone(),
                    type_name: t.type_name.clone(),
                    reason: e.to_string(),
                })
            }
            Err(e) => return Err(e),
        }
    }
    if plan.is_empty() {
        return Err(BagError::NoDefinitions {
            path: bag.path().to_path_buf(),
            types: skipped
                .iter()
                .map(|s| s.type_name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        });
    }
    let mut w = McapFileWriter::create(out, &options).map_err(write_err)?;
    for (k, r) in &plan {
        let t = &bag.topics()[*k];
        let mut meta = BTreeMap::new();
        meta.insert(
            "offered_qos_profiles".to_string(),
            t.offered_qos_profiles.clone(),
        );
        let schema = SchemaDef {
            name: &t.type_name,
            encoding: "ros2msg",
            data: r.text.as_bytes(),
        };
        let id = w
            .add_channel(&t.name, &t.serialization_format, Some(schema), &meta)
            .map_err(write_err)?;
        channels.insert(*k, id);
    }
    let wanted: Vec<usize> = channels.keys().copied().collect();
    let mut counts: BTreeMap<usize, u64> = BTreeMap::new();
    bag.for_each_message(&wanted, &mut |m| {
        let raw = raw_message(bag, m)?;
        if let Some(&ch) = channels.get(&m.topic) {
            w.write(ch, raw.log_time, raw.publish_time, raw.data)
                .map_err(write_err)?;
            *counts.entry(m.topic).or_default() += 1;
        }
        Ok(())
    })?;
    let mut record = BTreeMap::new();
    let names: Vec<String> = bag
        .files()
        .iter()
        .map(|f| {
            f.file_name()
                .map_or(String::new(), |n| n.to_string_lossy().into_owned())
        })
        .collect();
    record.insert("files".to_string(), names.join(","));
    record.insert("storage".to_string(), "sqlite3".to_string());
    if let Some(d) = bag.ros_distro() {
        record.insert("ros_distro".to_string(), d.to_string());
    }
    w.write_metadata(IMPORT_RECORD, &record)
        .map_err(write_err)?;
    let summary = w.finish().map_err(write_err)?;
    Ok(ImportSummary {
        out: summary.path,
        topics: plan
            .iter()
            .map(|(k, _)| {
                let t = &bag.topics()[*k];
                (
                    t.name.clone(),
                    t.type_name.clone(),
                    counts.get(k).copied().unwrap_or(0),
                )
            })
            .collect(),
        skipped,
    })
}
