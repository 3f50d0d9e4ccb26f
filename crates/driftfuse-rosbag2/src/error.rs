use std::path::PathBuf;

/// What can go wrong reading a bag. Every variant names the file (and the topic, type or row
/// where there is one) and says what to do.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BagError {
    /// The path is not a ROS 2 SQLite3 bag.
    #[error("{}: not a ROS 2 bag: {why}", .path.display())]
    NotABag {
        /// The path given.
        path: PathBuf,
        /// Why.
        why: String,
    },
    /// A file could not be read.
    #[error("{}: {source}", .path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// SQLite could not read a bag file.
    #[error("{}: {what}: {source} (is it a complete .db3 written by rosbag2? `sqlite3 FILE .tables` should list topics and messages)", .file.display())]
    Sqlite {
        /// The `.db3` file.
        file: PathBuf,
        /// What was being read.
        what: String,
        /// SQLite's error.
        source: rusqlite::Error,
    },
    /// The bag is compressed.
    #[error("{}: the bag is compressed (compression_mode {mode}); decompress it first: `ros2 bag convert -i BAG -o out.yaml` with compression_mode \"\" in out.yaml, or for FILE mode `zstd -d` each .db3.zstd and drop compression_* from metadata.yaml", .path.display())]
    Compressed {
        /// The bag directory.
        path: PathBuf,
        /// `FILE` or `MESSAGE`.
        mode: String,
    },
    /// Two files of one bag give a topic different types.
    #[error("{}: topic `{topic}` is {then} here but {first} in an earlier file of the bag", .file.display())]
    TopicConflict {
        /// The later file.
        file: PathBuf,
        /// The topic.
        topic: String,
        /// The type in the earlier file.
        first: String,
        /// The type in this file.
        then: String,
    },
    /// No definition of a message type a wanted topic needs.
    #[error("topic `{topic}`: no message definition of `{type_name}`{} (looked in {searched}); give a message path holding PKG/msg/TYPE.msg (`--msg-path DIR`, or msg_paths = [\"DIR\"] in the dataset), e.g. /opt/ros/humble/share or your workspace's install/PKG/share", .needed_by.as_ref().map_or(String::new(), |n| format!(", which {n} uses")))]
    MissingDefinition {
        /// The topic.
        topic: String,
        /// The type not found (`pkg/Type`).
        type_name: String,
        /// The type whose field uses it, when it is not the topic's own type.
        needed_by: Option<String>,
        /// Where it was looked for.
        searched: String,
    },
    /// A message definition found for a type does not parse.
    #[error("topic `{topic}`: the definition of `{type_name}` from {origin} does not parse: {reason}; fix the .msg file (each line `TYPE NAME`, `TYPE NAME=VALUE` or a # comment)")]
    BadDefinition {
        /// The topic.
        topic: String,
        /// The type (`pkg/Type`).
        type_name: String,
        /// Where the definition came from (a .msg file, or built in).
        origin: String,
        /// What is wrong, with its line.
        reason: String,
    },
    /// No topic of the bag has a definition, so nothing can be copied.
    #[error("{}: none of the bag's topics has a message definition (types: {types}); give --msg-path DIR holding their PKG/msg/TYPE.msg", .path.display())]
    NoDefinitions {
        /// The bag.
        path: PathBuf,
        /// The topics' types.
        types: String,
    },
    /// A message's timestamp is negative (MCAP and the pipeline count from the epoch).
    #[error("{} row {row}: topic `{topic}` has timestamp {timestamp_ns} ns, before 1970", .file.display())]
    BadTimestamp {
        /// The `.db3` file.
        file: PathBuf,
        /// The message's row id.
        row: i64,
        /// The topic.
        topic: String,
        /// The timestamp.
        timestamp_ns: i64,
    },
    /// A message did not decode with its definition.
    #[error("{} row {row}: topic `{topic}` ({type_name}) at {timestamp_ns} ns does not decode: {reason} (does the definition match the one the recorder used? a custom type's .msg must be the recorded version)", .file.display())]
    Decode {
        /// The `.db3` file.
        file: PathBuf,
        /// The message's row id.
        row: i64,
        /// The topic.
        topic: String,
        /// Its type.
        type_name: String,
        /// The receive time.
        timestamp_ns: i64,
        /// The decoder's reason.
        reason: String,
    },
    /// Selecting or decoding signals failed (a field missing or not numeric, a topic absent).
    #[error("{}", .0)]
    Signals(#[source] Box<driftfuse_mcap::IngestError>),
    /// Writing the MCAP copy failed.
    #[error("writing {}", .path.display())]
    Write {
        /// The output.
        path: PathBuf,
        /// The writer's error.
        source: Box<driftfuse_mcap::write::WriteError>,
    },
}
