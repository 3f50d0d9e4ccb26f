//! The series tables `driftfuse allan` reads, on arbitrary bytes: a Parquet column
//! (`driftfuse_allan::parquet::read_column`, polars-io's reader under the crate's panic guard)
//! and a text-table column (`driftfuse_allan::text::read_column_from`). The column asked for
//! follows the input's length: none (the default pick), `value`, or index 1.
//!
//! polars 0.55 panics on some malformed files (polars-parquet on a page's bit width, polars-utils
//! on a column chunk reaching past the end), and `read_column` turns those panics into errors.
//! libfuzzer-sys' panic hook would abort on them before the guard is reached, so the hook here
//! lets through panics raised in a polars crate (the guard must then catch them: if it does not,
//! libfuzzer-sys' own `catch_unwind` aborts and it is a finding) and aborts on any other.
#![no_main]

use std::sync::Once;

use driftfuse_fuzz::write_input;
use libfuzzer_sys::fuzz_target;

static HOOK: Once = Once::new();

fuzz_target!(|data: &[u8]| {
    HOOK.call_once(|| {
        let abort = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let in_polars = info
                .location()
                .is_some_and(|l| l.file().contains("/polars-"));
            if !in_polars {
                abort(info);
            }
        }));
    });
    let column = match data.len() % 3 {
        0 => None,
        1 => Some("value"),
        _ => Some("1"),
    };
    let path = write_input(data);
    let _ = driftfuse_allan::parquet::read_column(&path, column);
    let _ = driftfuse_allan::text::read_column_from(data, "fuzz.csv", column);
});
