//! The MCAP reader on arbitrary bytes through the summary: `read_messages` with
//! `ReadMode::Indexed`, `read_channels`, `inspect` (which checks the summary), and
//! `read_signals` (indexed) on the first numeric field of up to four channels `inspect` lists.
#![no_main]

use driftfuse_fuzz::{flags, signal_specs, write_input, Touch};
use driftfuse_mcap::{
    inspect, read_channels, read_messages, read_signals, InspectOptions, ReadMode, ReadOptions,
};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = write_input(data);
    let (verify_crc, strict) = flags(data);
    let options = ReadOptions {
        mode: ReadMode::Indexed,
        verify_crc,
        strict,
        ..ReadOptions::default()
    };
    let _ = read_messages(&path, &options, &mut Touch::default());
    let _ = read_channels(&path);
    let inspected = inspect(
        &path,
        &InspectOptions {
            strict,
            verify_crc,
            record_length_limit: 0,
        },
    );
    if let Ok(report) = inspected {
        let specs = signal_specs(
            report
                .channels
                .iter()
                .map(|c| (c.topic.as_str(), c.fields.as_slice())),
            data.len(),
        );
        if !specs.is_empty() {
            let _ = read_signals(&path, &specs, &options);
        }
    }
});
