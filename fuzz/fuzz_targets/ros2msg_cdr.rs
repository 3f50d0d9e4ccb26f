//! The ros2msg schema parser and the CDR decoder (driftfuse-mcap `decode`), through the public
//! decoder registry, as a `cdr` channel with a `ros2msg` schema gets them.
//!
//! Input: `schema name` NUL `schema text` NUL `message bytes` (a missing part is empty).
//! The decoder lists its numeric fields (from the schema alone and with the message as a
//! sample), compiles up to eight of them plus one made-up path, and extracts them from the
//! message.
#![no_main]

use std::sync::Arc;

use driftfuse_mcap::decode::{DecoderRegistry, Num};
use driftfuse_mcap::{ChannelInfo, SchemaInfo};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut parts = data.splitn(3, |&b| b == 0);
    let name = String::from_utf8_lossy(parts.next().unwrap_or_default()).into_owned();
    let schema = parts.next().unwrap_or_default().to_vec();
    let message = parts.next().unwrap_or_default();
    let channel = ChannelInfo {
        id: 1,
        topic: "/fuzz".into(),
        message_encoding: "cdr".into(),
        schema: Some(Arc::new(SchemaInfo {
            id: 1,
            name,
            encoding: "ros2msg".into(),
            data: schema,
        })),
        metadata: Default::default(),
    };
    let registry = DecoderRegistry::builtin();
    let Some(Ok(decoder)) = registry.decoder_for(&channel) else {
        return;
    };
    let listed = decoder.numeric_fields(None).unwrap_or_default();
    let _ = decoder.numeric_fields(Some(message));
    let mut paths: Vec<String> = listed
        .into_iter()
        .filter(|p| !p.starts_with('…'))
        .take(8)
        .collect();
    if let Ok(mut extractor) = decoder.compile(&paths) {
        let mut out = vec![Num::F64(0.0); paths.len()];
        let _ = extractor.extract(message, &mut out);
    }
    paths.push("header.stamp.sec[3].x".into());
    let _ = decoder.compile(&paths);
});
