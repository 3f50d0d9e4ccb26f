//! A bag on disk: its SQLite3 files, their topics and messages.
//!
//! A bag is a directory (`metadata.yaml` and `NAME_0.db3`, `NAME_1.db3`, ... as `ros2 bag
//! record` leaves it), one of its `.db3` files, or its `metadata.yaml`. The files are read in
//! the order `metadata.yaml` lists them (`relative_file_paths`), or by their split number when
//! it is absent: every `.db3` holds its own `topics` table, so the metadata is not needed
//! (`ros2 bag reindex` rebuilds it from them). Each file is opened read-only and immutable, so
//! reading never takes a lock or leaves a journal beside a bag on a read-only disk.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rusqlite::{Connection, OpenFlags};

use crate::defs::{short_name, Definitions, Resolved};
use crate::BagError;

/// One topic of a bag (merged over its files).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagTopic {
    /// Topic name, e.g. `/imu/data`.
    pub name: String,
    /// Message type as the bag writes it, e.g. `sensor_msgs/msg/Imu`.
    pub type_name: String,
    /// Serialization format, `cdr` for every rmw in use.
    pub serialization_format: String,
    /// The QoS profiles the recorder saw offered (YAML text), kept for an MCAP copy.
    pub offered_qos_profiles: String,
    /// Messages in all files.
    pub messages: u64,
    /// The earliest and latest receive time, ns (none without messages).
    pub span_ns: Option<(i64, i64)>,
}

/// One message as stored.
#[derive(Debug, Clone, Copy)]
pub struct BagMessage<'a> {
    /// Index into [`Bag::topics`].
    pub topic: usize,
    /// The recorder's receive time, ns since the epoch (the `timestamp` column).
    pub timestamp_ns: i64,
    /// The serialized message (CDR with its 4-byte encapsulation header).
    pub data: &'a [u8],
    /// Which file (index into [`Bag::files`]).
    pub file: usize,
    /// The message's row id in that file, for error messages.
    pub row: i64,
}

/// An opened bag.
#[derive(Debug)]
pub struct Bag {
    path: PathBuf,
    files: Vec<PathBuf>,
    topics: Vec<BagTopic>,
    /// Per file: its topic ids → index into `topics`.
    ids: Vec<BTreeMap<i64, usize>>,
    defs: Definitions,
    distro: Option<String>,
}

/// Whether `path` looks like a ROS 2 SQLite3 bag: a `.db3` file, a `metadata.yaml`, or a
/// directory holding either.
pub fn is_bag_path(path: &Path) -> bool {
    let ext = |p: &Path, e: &str| p.extension().is_some_and(|x| x.eq_ignore_ascii_case(e));
    if ext(path, "db3") || path.file_name().is_some_and(|n| n == "metadata.yaml") {
        return true;
    }
    path.is_dir()
        && (path.join("metadata.yaml").is_file()
            || std::fs::read_dir(path).is_ok_and(|d| d.flatten().any(|e| ext(&e.path(), "db3"))))
}

fn open_db(file: &Path) -> Result<Connection, BagError> {
    let flags = OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX;
    let conn = Connection::open_with_flags(file, flags).map_err(|source| BagError::Sqlite {
        file: file.to_path_buf(),
        what: "opening".into(),
        source,
    })?;
    Ok(conn)
}

/// The split number of `NAME_N.db3` (files without one sort first, by name).
fn split_number(p: &Path) -> Option<u64> {
    let stem = p.file_stem()?.to_str()?;
    stem.rsplit_once('_')?.1.parse().ok()
}

/// The files `metadata.yaml` lists under `relative_file_paths`, in order. The file is YAML as
/// rosbag2 writes it (yaml-cpp, block style); only that list is read.
fn listed_files(metadata: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut lines = metadata
        .lines()
        .skip_while(|l| l.trim() != "relative_file_paths:");
    lines.next();
    for line in lines {
        match line.trim().strip_prefix("- ") {
            Some(f) => out.push(f.trim().trim_matches('"').trim_matches('\'').to_string()),
            None => break,
        }
    }
    out
}

/// The bag's compression, from `metadata.yaml`: `""`, `FILE` or `MESSAGE`.
fn compression_mode(metadata: &str) -> String {
    metadata
        .lines()
        .find_map(|l| l.trim().strip_prefix("compression_mode:"))
        .map(|v| v.trim().trim_matches('"').to_string())
        .unwrap_or_default()
}

/// The bag's directory and data files, in reading order.
fn bag_files(path: &Path) -> Result<(PathBuf, Vec<PathBuf>), BagError> {
    let not_a_bag = |why: String| BagError::NotABag {
        path: path.to_path_buf(),
        why,
    };
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("db3"))
    {
        if !path.is_file() {
            return Err(not_a_bag("no such file".into()));
        }
        return Ok((path.to_path_buf(), vec![path.to_path_buf()]));
    }
    let dir = if path.file_name().is_some_and(|n| n == "metadata.yaml") {
        path.parent().unwrap_or(Path::new(".")).to_path_buf()
    } else {
        path.to_path_buf()
    };
    let entries = std::fs::read_dir(&dir).map_err(|source| BagError::Io {
        path: dir.clone(),
        source,
    })?;
    let mut present: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
    present.sort();
    let metadata = std::fs::read_to_string(dir.join("metadata.yaml")).ok();
    let mode = metadata
        .as_deref()
        .map(compression_mode)
        .unwrap_or_default();
    let zstd = present
        .iter()
        .any(|p| p.to_string_lossy().ends_with(".db3.zstd"));
    if zstd || !mode.is_empty() {
        return Err(BagError::Compressed {
            path: dir,
            mode: if mode.is_empty() { "FILE".into() } else { mode },
        });
    }
    let listed = metadata.as_deref().map(listed_files).unwrap_or_default();
    let files: Vec<PathBuf> = if listed.is_empty() {
        let mut db3: Vec<PathBuf> = present
            .into_iter()
            .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("db3")))
            .collect();
        db3.sort_by(|a, b| split_number(a).cmp(&split_number(b)).then(a.cmp(b)));
        db3
    } else {
        listed.iter().map(|f| dir.join(f)).collect()
    };
    if let Some(missing) = files.iter().find(|f| !f.is_file()) {
        return Err(not_a_bag(format!(
            "metadata.yaml lists {}, which is missing",
            missing.display()
        )));
    }
    if files.is_empty() {
        let mcap = metadata
            .as_deref()
            .is_some_and(|m| m.contains("storage_identifier: mcap"));
        return Err(not_a_bag(if mcap {
            "the bag is stored as MCAP (storage_identifier: mcap): give the .mcap file itself as the path".into()
        } else {
            "no .db3 file in it".into()
        }));
    }
    Ok((dir, files))
}

/// Whether a table exists in the file.
fn has_table(conn: &Connection, name: &str) -> bool {
    conn.query_row(
        "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?1",
        [name],
        |_| Ok(()),
    )
    .is_ok()
}

impl Bag {
    /// Opens the bag at `path` (a directory, a `.db3` file or a `metadata.yaml`), with message
    /// definitions also searched under `msg_paths`.
    ///
    /// # Errors
    /// [`BagError::NotABag`], [`BagError::Compressed`], [`BagError::Sqlite`] for a file SQLite
    /// cannot read or that lacks rosbag2's tables, [`BagError::TopicConflict`] when two files
    /// give one topic different types.
    pub fn open(path: &Path, msg_paths: &[PathBuf]) -> Result<Bag, BagError> {
        for p in msg_paths {
            crate::defs::check_msg_path(p)?;
        }
        let (root, files) = bag_files(path)?;
        let mut bag = Bag {
            path: root,
            files: Vec::new(),
            topics: Vec::new(),
            ids: Vec::new(),
            defs: Definitions {
                bag: BTreeMap::new(),
                msg_paths: msg_paths.to_vec(),
            },
            distro: None,
        };
        for file in files {
            bag.add_file(file)?;
        }
        Ok(bag)
    }

    fn add_file(&mut self, file: PathBuf) -> Result<(), BagError> {
        let conn = open_db(&file)?;
        let sql_err = |what: &str| {
            let file = file.clone();
            let what = what.to_string();
            move |source| BagError::Sqlite { file, what, source }
        };
        if !has_table(&conn, "topics") || !has_table(&conn, "messages") {
            return Err(BagError::NotABag {
                path: file.clone(),
                why: "an SQLite file without rosbag2's `topics` and `messages` tables".into(),
            });
        }
        if has_table(&conn, "schema") {
            if let Ok(d) = conn.query_row("SELECT ros_distro FROM schema", [], |r| {
                r.get::<_, String>(0)
            }) {
                if !d.is_empty() {
                    self.distro = Some(d);
                }
            }
        }
        if has_table(&conn, "message_definitions") {
            let mut st = conn
                .prepare("SELECT topic_type, encoding, encoded_message_definition FROM message_definitions")
                .map_err(sql_err("reading message_definitions"))?;
            let rows = st
                .query_map([], |r| {
                    Ok((
                        r.get::<_, String>(0)?,
                        r.get::<_, String>(1)?,
                        r.get::<_, String>(2)?,
                    ))
                })
                .map_err(sql_err("reading message_definitions"))?;
            for row in rows {
                let (ty, encoding, text) = row.map_err(sql_err("reading message_definitions"))?;
                if encoding == "ros2msg" && !text.trim().is_empty() {
                    self.defs.bag.insert(short_name(&ty), text);
                }
            }
        }
        let mut ids = BTreeMap::new();
        let mut st = conn
            .prepare(
                "SELECT t.id, t.name, t.type, t.serialization_format, t.offered_qos_profiles, \
                 COUNT(m.id), MIN(m.timestamp), MAX(m.timestamp) \
                 FROM topics t LEFT JOIN messages m ON m.topic_id = t.id GROUP BY t.id ORDER BY t.id",
            )
            .map_err(sql_err("reading topics"))?;
        let rows = st
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    BagTopic {
                        name: r.get(1)?,
                        type_name: r.get(2)?,
                        serialization_format: r.get(3)?,
                        offered_qos_profiles: r.get(4)?,
                        messages: r.get::<_, i64>(5)?.max(0) as u64,
                        span_ns: match (r.get::<_, Option<i64>>(6)?, r.get::<_, Option<i64>>(7)?) {
                            (Some(a), Some(b)) => Some((a, b)),
                            _ => None,
                        },
                    },
                ))
            })
            .map_err(sql_err("reading topics"))?;
        for row in rows {
            let (id, t) = row.map_err(sql_err("reading topics"))?;
            let k = match self.topics.iter().position(|x| x.name == t.name) {
                Some(k) => {
                    if self.topics[k].type_name != t.type_name {
                        return Err(BagError::TopicConflict {
                            file: file.clone(),
                            topic: t.name,
                            first: self.topics[k].type_name.clone(),
                            then: t.type_name,
                        });
                    }
                    let x = &mut self.topics[k];
                    x.messages += t.messages;
                    x.span_ns = match (x.span_ns, t.span_ns) {
                        (Some((a, b)), Some((c, d))) => Some((a.min(c), b.max(d))),
                        (a, b) => a.or(b),
                    };
                    k
                }
                None => {
                    self.topics.push(t);
                    self.topics.len() - 1
                }
            };
            ids.insert(id, k);
        }
        self.ids.push(ids);
        self.files.push(file);
        Ok(())
    }

    /// The bag's directory (or its one `.db3` file).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The data files, in reading order.
    pub fn files(&self) -> &[PathBuf] {
        &self.files
    }

    /// The topics, in the order the first file that has each lists them.
    pub fn topics(&self) -> &[BagTopic] {
        &self.topics
    }

    /// The ROS distribution the recorder names (rosbag2's `schema` table), when it does.
    pub fn ros_distro(&self) -> Option<&str> {
        self.distro.as_deref()
    }

    /// The `ros2msg` schema of a topic's type (see [`crate::defs`] for where it is looked for).
    ///
    /// # Errors
    /// [`BagError::MissingDefinition`] naming the type found nowhere and where it was looked for.
    pub fn definition(&self, topic: &BagTopic) -> Result<Resolved, BagError> {
        self.defs.resolve(&topic.name, &topic.type_name)
    }

    /// The first message of topic `index` (by receive time), if it has one.
    ///
    /// # Errors
    /// [`BagError::Sqlite`].
    pub fn first_message(&self, index: usize) -> Result<Option<Vec<u8>>, BagError> {
        let mut found = None;
        for (k, file) in self.files.iter().enumerate() {
            let Some(id) = self.ids[k]
                .iter()
                .find(|(_, &t)| t == index)
                .map(|(id, _)| *id)
            else {
                continue;
            };
            let conn = open_db(file)?;
            let row = conn.query_row(
                "SELECT timestamp, data FROM messages WHERE topic_id = ?1 ORDER BY timestamp, id LIMIT 1",
                [id],
                |r| Ok((r.get::<_, i64>(0)?, r.get::<_, Vec<u8>>(1)?)),
            );
            match row {
                Ok((t, d)) => {
                    if found.as_ref().is_none_or(|(u, _)| t < *u) {
                        found = Some((t, d));
                    }
                }
                Err(rusqlite::Error::QueryReturnedNoRows) => {}
                Err(source) => {
                    return Err(BagError::Sqlite {
                        file: file.clone(),
                        what: "reading a message".into(),
                        source,
                    })
                }
            }
        }
        Ok(found.map(|(_, d)| d))
    }

    /// Calls `f` with every message of the topics `wanted` (indices into [`Bag::topics`]),
    /// file by file, each file in receive-time order (ties in recording order),
    /// as `ros2 bag play` reads them.
    ///
    /// # Errors
    /// [`BagError::Sqlite`] for a row SQLite cannot read; whatever `f` returns.
    pub fn for_each_message(
        &self,
        wanted: &[usize],
        f: &mut dyn FnMut(&BagMessage<'_>) -> Result<(), BagError>,
    ) -> Result<(), BagError> {
        for (k, file) in self.files.iter().enumerate() {
            let ids: Vec<i64> = self.ids[k]
                .iter()
                .filter(|(_, t)| wanted.contains(t))
                .map(|(id, _)| *id)
                .collect();
            if ids.is_empty() {
                continue;
            }
            let conn = open_db(file)?;
            let list = ids.iter().map(i64::to_string).collect::<Vec<_>>().join(",");
            let sql = format!(
                "SELECT id, topic_id, timestamp, data FROM messages \
                 WHERE topic_id IN ({list}) ORDER BY timestamp, id"
            );
            let sql_err = |source| BagError::Sqlite {
                file: file.clone(),
                what: "reading messages".into(),
                source,
            };
            let mut st = conn.prepare(&sql).map_err(sql_err)?;
            let mut rows = st.query([]).map_err(sql_err)?;
            while let Some(r) = rows.next().map_err(sql_err)? {
                let row: i64 = r.get(0).map_err(sql_err)?;
                let topic_id: i64 = r.get(1).map_err(sql_err)?;
                let timestamp_ns: i64 = r.get(2).map_err(sql_err)?;
                let data = r
                    .get_ref(3)
                    .map_err(sql_err)?
                    .as_blob()
                    .map_err(|e| sql_err(e.into()))?;
                let Some(&topic) = self.ids[k].get(&topic_id) else {
                    continue;
                };
                f(&BagMessage {
                    topic,
                    timestamp_ns,
                    data,
                    file: k,
                    row,
                })?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metadata_lists_files_in_order() {
        let m = "rosbag2_bagfile_information:\n  version: 5\n  relative_file_paths:\n    - b_1.db3\n    - b_0.db3\n  files:\n    - path: b_1.db3\n";
        assert_eq!(listed_files(m), ["b_1.db3", "b_0.db3"]);
        assert_eq!(
            compression_mode("  compression_format: \"\"\n  compression_mode: \"\"\n"),
            ""
        );
        assert_eq!(compression_mode("  compression_mode: MESSAGE\n"), "MESSAGE");
        assert_eq!(split_number(Path::new("run_12.db3")), Some(12));
        assert_eq!(split_number(Path::new("run.db3")), None);
    }
}
