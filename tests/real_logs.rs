//! Real recorded logs (tests/data/real, provenance and licences in its README) as a new user
//! brings them: a MAVLink IMU table in mrad/s with its temperature, run directly from CSV, from
//! a European export of the same rows, and from the MCAP `driftfuse import` writes; no truth
//! topic, so the verdict is the residual against the measured bias; one model that cannot fit
//! and the fusion over it become error rows of a partial run, not an abort.

mod common;
use common::{driftfuse, report, rov_pipeline, run_pipeline as run, ROV_TABLE};

use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/real")
        .join(name)
}

/// The pipeline of tests/common over the table (or its MCAP); `table` is the dataset's table
/// section (empty for MCAP).
fn pipeline(path: &Path, table: &str, extra_models: &str) -> String {
    rov_pipeline(path, &ROV_TABLE, table, extra_models)
}

const CSV_TABLE: &str = "[datasets.rov.table]\ntime = \"t_s\"";

#[test]
fn a_mavlink_table_in_mrad_per_s_runs_from_csv_from_a_european_export_and_from_its_import() {
    let dir = tempfile::tempdir().unwrap();
    let csv = data("ardusub_imu.csv");
    let (o, a) = run(dir.path(), "csv", &pipeline(&csv, CSV_TABLE, ""));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = report(&a);
    // Without truth the rank is the residual, and the report says why.
    assert_eq!(r["rank_by"], "residual_centred");
    let notes = r["method_notes"].to_string();
    assert!(notes.contains("without a [truth] signal"), "{notes}");
    let e = &r["evaluations"][0];
    let rows = e["rows"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["raw", "temp_ls", "temp_svr", "fused"]);
    for row in rows {
        assert!(row["rmse_dph"].is_null(), "no truth, no RMSE: {row}");
        let res = row["residual_rmse_centred_dph"].as_f64().unwrap();
        assert!(res.is_finite() && res > 0.0, "{row}");
        assert!(row["rank"].as_u64().is_some(), "{row}");
        assert!(row["adev_at_dph"]["10s"].as_f64().unwrap() > 0.0, "{row}");
        assert!(row["error"].is_null());
    }
    // The raw residual is the bias itself: its centred RMSE is the bias's spread on 10 s
    // means. The z axis logged at 2 Hz has a population std of 7.47 mrad/s over all rows
    // (tests/data/real/README.md); 10 s means of a moving ROV's rate keep most of it.
    let raw = rows[0]["residual_rmse_centred_dph"].as_f64().unwrap();
    let mrad_s_in_dph = 0.18 / std::f64::consts::PI * 3600.0;
    assert!(
        raw > 0.5 * mrad_s_in_dph && raw < 7.47 * 1.5 * mrad_s_in_dph,
        "raw centred residual {raw} deg/h"
    );
    // The simplex fusion of two members fitted on one temperature ramp did not abort.
    let w = rows[3]["weights"].as_object().unwrap();
    let sum: f64 = w.values().map(|v| v.as_f64().unwrap()).sum();
    assert!((sum - 1.0).abs() < 1e-9, "{w:?}");

    // The same rows as a semicolon export with decimal commas, a BOM, CRLF and comments.
    let euro = data("ardusub_imu_semicolon.csv");
    let (o, b) = run(dir.path(), "euro", &pipeline(&euro, CSV_TABLE, ""));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read(a.join("report.json")).unwrap(),
        std::fs::read(b.join("report.json")).unwrap(),
        "the European export must give the same report"
    );

    // Imported as MCAP: the same topic and fields, the same report.
    let mcap = dir.path().join("rov.mcap");
    let o = driftfuse(
        &[
            "import",
            csv.to_str().unwrap(),
            "--time",
            "t_s",
            "--out",
            mcap.to_str().unwrap(),
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (o, c) = run(dir.path(), "mcap", &pipeline(&mcap, "", ""));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        std::fs::read(a.join("report.json")).unwrap(),
        std::fs::read(c.join("report.json")).unwrap(),
        "the imported MCAP must give the same report as its table"
    );
}

#[test]
fn iso_times_read_as_the_same_rows_up_to_their_millisecond_rounding() {
    let dir = tempfile::tempdir().unwrap();
    let csv = data("ardusub_imu.csv");
    let table = "[datasets.rov.table]\ntime = \"time_iso\"\ntime_format = \"iso8601\"";
    let (o, out) = run(dir.path(), "iso", &pipeline(&csv, table, ""));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = report(&out);
    let e = &r["evaluations"][0];
    // 263.5 s, 40 % held out on a 2 s grid.
    let n = e["rows_evaluated"].as_u64().unwrap();
    assert!((40..=60).contains(&n), "{n} rows");
}

#[test]
fn a_model_that_cannot_fit_is_an_error_row_and_the_fusion_over_it_is_skipped() {
    let dir = tempfile::tempdir().unwrap();
    let csv = data("ardusub_imu.csv");
    // A lag longer than the log: the model has no training row.
    let broken = r#"
[models.late]
role = "submodel"
kind = "poly_ls"
features = ["lag(T, 100h)"]
terms = ["1", "lag(T, 100h)"]

[models.late_fused]
role = "fusion"
kind = "fusion"
members = ["temp_ls", "late"]
rule = "simplex_ls"
cv = { folds = 3, guard = "10s" }
"#;
    let (o, out) = run(dir.path(), "partial", &pipeline(&csv, CSV_TABLE, broken));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "a partial run exits 3: {stderr}");
    assert!(stderr.contains("the run is partial"), "{stderr}");
    assert!(stderr.contains("late on rov"), "{stderr}");
    let r = report(&out);
    let rows = r["evaluations"][0]["rows"].as_array().unwrap();
    let row = |n: &str| rows.iter().find(|r| r["name"] == n).unwrap().clone();
    let late = row("late");
    assert!(late["error"].as_str().unwrap().contains("late"), "{late}");
    assert!(late["rank"].is_null() && late["b_deg_h"].is_null());
    let skipped = row("late_fused")["error"].as_str().unwrap().to_string();
    assert!(
        skipped.contains("skipped: member `late` failed"),
        "{skipped}"
    );
    // Everything else is there, ranked, and written.
    assert!(row("fused")["rank"].as_u64().is_some());
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("**failed:**"), "{md}");
    let model = std::fs::read_to_string(out.join("model.json")).unwrap();
    assert!(model.contains("temp_ls") && !model.contains("\"late\""));
}

#[test]
fn table_mistakes_name_the_file_line_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let csv = data("ardusub_imu.csv");
    let text = pipeline(&csv, CSV_TABLE, "").replace("gyro_z_mrad_s", "gyro_q_mrad_s");
    let (o, _) = run(dir.path(), "typo", &text);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        e.contains("ardusub_imu.csv") && e.contains("no column `gyro_q_mrad_s`"),
        "{e}"
    );
    assert!(e.contains("did you mean `gyro_"), "{e}");
    // The ISO column read as seconds: the line and the fix.
    let text = pipeline(&csv, "[datasets.rov.table]\ntime = \"time_iso\"", "");
    let (o, _) = run(dir.path(), "isosec", &text);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("ardusub_imu.csv:2") && e.contains("time_format"),
        "{e}"
    );
    // A table without its time column named.
    let (o, _) = run(dir.path(), "notable", &pipeline(&csv, "", ""));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("datasets.rov.path") && e.contains("[datasets.rov.table]"),
        "{e}"
    );
    // A unit that is not one.
    let text = pipeline(&csv, CSV_TABLE, "").replace("mrad/s", "mrad/fortnight");
    let (o, _) = run(dir.path(), "unit", &text);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("`fortnight` is not a time") && e.contains("dps"),
        "{e}"
    );
}

#[test]
fn a_px4_table_with_signals_at_two_rates_imports_with_blank_cells_as_null() {
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("px4.mcap");
    let o = driftfuse(
        &[
            "import",
            data("px4_gyro.csv").to_str().unwrap(),
            "--time",
            "timestamp_us",
            "--time-format",
            "microseconds",
            "--out",
            mcap.to_str().unwrap(),
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = driftfuse(&["inspect", mcap.to_str().unwrap(), "--json"], dir.path());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let text = j.to_string();
    // 1298 gyro rows and 6 temperature rows, none sharing a timestamp (README).
    assert!(text.contains("1304"), "{text}");
    // inspect lists the numeric fields of the first message; the temperature's first cell is
    // blank there (null), so only the gyro axes show.
    for f in ["gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s"] {
        assert!(text.contains(f), "{f}: {text}");
    }
    // The temperature's six samples read back through the table's topic and field: every
    // other message holds null there, a NaN sample that resampling leaves out.
    let specs = [
        driftfuse_mcap::SignalSpec::new("T", "/table", "temp_c"),
        driftfuse_mcap::SignalSpec::new("g", "/table", "gyro_x_rad_s"),
    ];
    let set = driftfuse_mcap::read_signals(&mcap, &specs, &Default::default()).unwrap();
    let finite = |i: usize| {
        let c = set.signals[i].frame.column("value").unwrap();
        c.f64()
            .unwrap()
            .into_no_null_iter()
            .filter(|v| v.is_finite())
            .count()
    };
    assert_eq!((finite(0), finite(1)), (6, 1298));
}

#[test]
fn the_readme_csv_example_runs_as_shipped() {
    let dir = tempfile::tempdir().unwrap();
    let pipeline =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/examples/csv-imu-log.toml");
    let out = dir.path().join("run");
    let o = driftfuse(
        &[
            "run",
            pipeline.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "-q",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = report(&out);
    assert_eq!(r["rank_by"], "residual_centred");
    // in-sample and the chronological hold-out, four rows each, every row with a residual.
    let evals = r["evaluations"].as_array().unwrap();
    assert_eq!(evals.len(), 2);
    for e in evals {
        for row in e["rows"].as_array().unwrap() {
            assert!(row["residual_rmse_centred_dph"].as_f64().is_some(), "{row}");
            assert!(row["adev_at_dph"]["10s"].as_f64().is_some(), "{row}");
            // 30 s is past the last octave τ (N/4) of the 105 s hold-out: left out there.
            let has_30 = row["adev_at_dph"]["30s"].as_f64().is_some();
            assert_eq!(has_30, e["segment"] == "train", "{row}");
        }
    }
}
