//! The MCAP reader on arbitrary bytes from start to end: `read_messages` with
//! `ReadMode::Streamed`, `read_signals` (streamed) on the first numeric field of up to four
//! channels (fields listed by the built-in decoders from the schema), `read_series` (the reader
//! `driftfuse allan` uses), `read_metadata` and `for_each_attachment`.
#![no_main]

use driftfuse_fuzz::{flags, signal_specs, write_input, Touch};
use driftfuse_mcap::decode::DecoderRegistry;
use driftfuse_mcap::{
    for_each_attachment, read_channels, read_messages, read_metadata, read_series, read_signals,
    ReadMode, ReadOptions,
};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = write_input(data);
    let (verify_crc, strict) = flags(data);
    let options = ReadOptions {
        mode: ReadMode::Streamed,
        verify_crc,
        strict,
        ..ReadOptions::default()
    };
    let _ = read_messages(&path, &options, &mut Touch::default());
    let _ = read_metadata(&path);
    let mut attachments = 0usize;
    let _ = for_each_attachment(&path, &mut |a| {
        attachments += a.data.len();
        Ok(())
    });
    let Ok(channels) = read_channels(&path) else {
        return;
    };
    let registry = DecoderRegistry::builtin();
    let listed: Vec<(String, Vec<String>)> = channels
        .iter()
        .take(4)
        .map(|c| {
            let fields = match registry.decoder_for(c) {
                Some(Ok(decoder)) => decoder.numeric_fields(None).unwrap_or_default(),
                _ => Vec::new(),
            };
            (c.topic.clone(), fields)
        })
        .collect();
    let specs = signal_specs(
        listed.iter().map(|(t, f)| (t.as_str(), f.as_slice())),
        data.len(),
    );
    if let Some(first) = specs.first() {
        let _ = read_signals(&path, &specs, &options);
        let _ = read_series(&path, &first.topic, &first.field, 10.0);
    }
});
