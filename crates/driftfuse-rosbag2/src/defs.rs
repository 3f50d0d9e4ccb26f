//! Message definitions for a bag's topics, as MCAP's `ros2msg` schema text: the root type's
//! fields, then one section per type it uses, headed `MSG: pkg/Type` after a line of `=`.
//!
//! Where a type's definition comes from, first match wins:
//! 1. the bag itself (the `message_definitions` table rosbag2 writes since Iron; encoding
//!    `ros2msg`, already the full text with its dependencies);
//! 2. the user's message paths, laid out as ROS installs them: `DIR/pkg/msg/Type.msg` (e.g.
//!    `/opt/ros/humble/share`, or a workspace's `install/PKG/share`) or `DIR/pkg/Type.msg`;
//! 3. the definitions built in ([`crate::builtin`]): builtin_interfaces, std_msgs,
//!    geometry_msgs, sensor_msgs and nav_msgs types.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::fmt;
use std::path::{Path, PathBuf};

use driftfuse_mcap::decode::ros2msg_dependencies;

use crate::builtin::builtin;
use crate::BagError;

/// Where one definition came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DefinitionSource {
    /// The bag's own `message_definitions` table.
    Bag,
    /// A `.msg` file under one of the message paths.
    File(PathBuf),
    /// driftfuse's built-in definitions.
    BuiltIn,
}

impl fmt::Display for DefinitionSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DefinitionSource::Bag => f.write_str("the bag"),
            DefinitionSource::File(p) => write!(f, "{}", p.display()),
            DefinitionSource::BuiltIn => f.write_str("built in"),
        }
    }
}

/// A topic type's schema, ready for the CDR decoder or an MCAP Schema record.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Resolved {
    /// The `ros2msg` text: the root definition and every dependency's section.
    pub text: String,
    /// Where the root definition came from.
    pub source: DefinitionSource,
    /// Every type in the text, root first, each with where it came from.
    pub types: Vec<(String, DefinitionSource)>,
}

/// `pkg/msg/Type` (how bags name types) and `pkg/Type` both become `pkg/Type`.
pub(crate) fn short_name(name: &str) -> String {
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => name.to_string(),
    }
}

/// The definitions available to one bag: its own table and the user's message paths, over the
/// built-in set.
#[derive(Debug, Clone, Default)]
pub(crate) struct Definitions {
    /// `pkg/Type` → full `ros2msg` text, from the bag.
    pub(crate) bag: BTreeMap<String, String>,
    pub(crate) msg_paths: Vec<PathBuf>,
}

impl Definitions {
    /// One type's own definition (no dependency sections) from the message paths or the
    /// built-in set.
    fn one(&self, name: &str) -> Result<Option<(String, DefinitionSource)>, BagError> {
        let (pkg, ty) = name.split_once('/').unwrap_or(("", name));
        for dir in &self.msg_paths {
            for candidate in [
                dir.join(pkg).join("msg").join(format!("{ty}.msg")),
                dir.join(pkg).join(format!("{ty}.msg")),
            ] {
                if candidate.is_file() {
                    let text =
                        std::fs::read_to_string(&candidate).map_err(|source| BagError::Io {
                            path: candidate.clone(),
                            source,
                        })?;
                    return Ok(Some((text, DefinitionSource::File(candidate))));
                }
            }
        }
        Ok(builtin(name).map(|t| (t.to_string(), DefinitionSource::BuiltIn)))
    }

    /// Where a missing type was looked for, in words.
    pub(crate) fn searched(&self, name: &str) -> String {
        let (pkg, ty) = name.split_once('/').unwrap_or(("", name));
        let mut places = vec!["the bag".to_string()];
        places.extend(self.msg_paths.iter().map(|d| {
            d.join(pkg)
                .join("msg")
                .join(format!("{ty}.msg"))
                .display()
                .to_string()
        }));
        places.push("the built-in definitions".into());
        places.join(", ")
    }

    /// The full schema text of `type_name` (`pkg/msg/Type` or `pkg/Type`) for `topic`.
    ///
    /// # Errors
    /// [`BagError::MissingDefinition`] naming the first type found nowhere and the type that
    /// needs it; [`BagError::Io`] for a `.msg` file that cannot be read.
    pub(crate) fn resolve(&self, topic: &str, type_name: &str) -> Result<Resolved, BagError> {
        let root = short_name(type_name);
        if let Some(text) = self.bag.get(&root) {
            return Ok(Resolved {
                text: text.clone(),
                source: DefinitionSource::Bag,
                types: vec![(root, DefinitionSource::Bag)],
            });
        }
        let mut text = String::new();
        let mut types = Vec::new();
        let mut seen = BTreeSet::from([root.clone()]);
        let mut queue = VecDeque::from([(root.clone(), None::<String>)]);
        while let Some((name, needed_by)) = queue.pop_front() {
            let Some((own, source)) = self.one(&name)? else {
                return Err(BagError::MissingDefinition {
                    topic: topic.to_string(),
                    type_name: name.clone(),
                    needed_by,
                    searched: self.searched(&name),
                });
            };
            if !types.is_empty() {
                text.push_str(&"=".repeat(80));
                text.push_str(&format!("\nMSG: {name}\n"));
            }
            text.push_str(&own);
            if !own.is_empty() && !own.ends_with('\n') {
                text.push('\n');
            }
            let deps = ros2msg_dependencies(&name, &own).map_err(|e| BagError::BadDefinition {
                topic: topic.to_string(),
                type_name: name.clone(),
                origin: source.to_string(),
                reason: e.to_string(),
            })?;
            for dep in deps {
                if seen.insert(dep.clone()) {
                    queue.push_back((dep, Some(name.clone())));
                }
            }
            types.push((name, source));
        }
        let source = types[0].1.clone();
        Ok(Resolved {
            text,
            source,
            types,
        })
    }
}

/// Whether `path` names a readable directory (for message paths given by a user).
pub(crate) fn check_msg_path(path: &Path) -> Result<(), BagError> {
    if path.is_dir() {
        Ok(())
    } else {
        Err(BagError::NotABag {
            path: path.to_path_buf(),
            why: "a message path must be a directory holding PKG/msg/TYPE.msg files".into(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dependencies_follow_ros_naming() {
        let deps = ros2msg_dependencies(
            "sensor_msgs/NavSatFix",
            "Header header # stamp\nNavSatStatus status\nuint8 A=1\nfloat64[9] c\n\
             geometry_msgs/msg/Vector3[] v\nstring<=8 s\nint8 B = 2\nHeader again\n",
        )
        .unwrap();
        assert_eq!(
            deps,
            [
                "std_msgs/Header",
                "sensor_msgs/NavSatStatus",
                "geometry_msgs/Vector3"
            ]
        );
    }

    #[test]
    fn imu_resolves_with_every_dependency_once() {
        let d = Definitions::default();
        let r = d.resolve("/imu", "sensor_msgs/msg/Imu").unwrap();
        let names: Vec<&str> = r.types.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "sensor_msgs/Imu",
                "std_msgs/Header",
                "geometry_msgs/Quaternion",
                "geometry_msgs/Vector3",
                "builtin_interfaces/Time"
            ]
        );
        assert_eq!(r.text.matches("MSG: ").count(), 4);
        assert!(r.text.starts_with("std_msgs/Header header\n"));
    }

    #[test]
    fn a_missing_type_names_who_needs_it() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("my_msgs/msg")).unwrap();
        std::fs::write(
            dir.path().join("my_msgs/msg/Rig.msg"),
            "std_msgs/Header header\nPzt pzt\nfloat64 intensity\n",
        )
        .unwrap();
        let d = Definitions {
            msg_paths: vec![dir.path().to_path_buf()],
            ..Definitions::default()
        };
        match d.resolve("/rig", "my_msgs/msg/Rig") {
            Err(BagError::MissingDefinition {
                type_name,
                needed_by,
                ..
            }) => {
                assert_eq!(type_name, "my_msgs/Pzt");
                assert_eq!(needed_by.as_deref(), Some("my_msgs/Rig"));
            }
            other => panic!("{other:?}"),
        }
        // A definition the decoder could not parse is refused here, naming its file.
        std::fs::write(dir.path().join("my_msgs/msg/Pzt.msg"), "float64\n").unwrap();
        match d.resolve("/rig", "my_msgs/msg/Rig") {
            Err(e @ BagError::BadDefinition { .. }) => {
                let text = e.to_string();
                assert!(
                    text.contains("Pzt.msg") && text.contains("line 1"),
                    "{text}"
                );
            }
            other => panic!("{other:?}"),
        }
        std::fs::write(dir.path().join("my_msgs/msg/Pzt.msg"), "float64 freq_hz\n").unwrap();
        let r = d.resolve("/rig", "my_msgs/msg/Rig").unwrap();
        assert!(matches!(r.source, DefinitionSource::File(_)));
        assert_eq!(
            r.types[1],
            ("std_msgs/Header".into(), DefinitionSource::BuiltIn)
        );
    }
}
