//! driftfuse-export alone on a run's model.json: prints the fused model (or the row given) as
//! one dependency-free C99 file.
//!
//! `cargo run -p driftfuse-export --example export_c -- runs/paper/model.json [ROW] > model.c`

use driftfuse_export::{export, ExportOptions, Lang, RunModels};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let Some(path) = args.next() else {
        eprintln!("usage: export_c MODEL.json [ROW]");
        std::process::exit(2);
    };
    let row = args.next();
    let text = std::fs::read_to_string(&path)?;
    let run = RunModels::from_json(&text, path.as_ref())?;
    let selected = run.select(None, row.as_deref())?;
    let out = export(
        &run,
        &selected,
        &ExportOptions {
            lang: Lang::C,
            ..ExportOptions::default()
        },
    )?;
    print!("{}", out.source);
    eprintln!("row `{}`: {} bytes of C", selected.row, out.source.len());
    Ok(())
}
