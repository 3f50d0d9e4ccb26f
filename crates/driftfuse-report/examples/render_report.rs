//! driftfuse-report alone on a run's report.json: prints the Markdown report and writes the
//! self-contained HTML beside nothing but the given path.
//!
//! `cargo run -p driftfuse-report --example render_report -- runs/paper/report.json [OUT.html]`

use driftfuse_report::{render_markdown, render_report_html, write_atomic, RunReport};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let Some(path) = args.next() else {
        eprintln!("usage: render_report REPORT.json [OUT.html]");
        std::process::exit(2);
    };
    let text = std::fs::read_to_string(&path)?;
    let report: RunReport = serde_json::from_str(&text)?;
    print!("{}", render_markdown(&report));
    if let Some(out) = args.next() {
        // No figures: the HTML carries the tables only.
        write_atomic(out.as_ref(), render_report_html(&report, &[]).as_bytes())?;
        eprintln!("wrote {out}");
    }
    Ok(())
}
