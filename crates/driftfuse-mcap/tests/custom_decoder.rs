//! The decoder registry is an extension point: a decoder registered for an encoding the crate
//! does not know is used by `read_signals_with` and listed by `inspect_with`, while the
//! built-in registry reports the channel as undecodable.

use std::collections::BTreeMap;

use driftfuse_mcap::decode::{DecodeError, DecoderRegistry, FieldExtractor, MessageDecoder, Num};
use driftfuse_mcap::write::{McapFileWriter, SchemaDef, WriterOptions};
use driftfuse_mcap::{
    inspect, inspect_with, read_signals_with, InspectOptions, ReadOptions, SignalSpec,
};

/// `x-csv`: a message is `a,b` in ASCII; the schema text names the two columns.
struct CsvDecoder {
    columns: Vec<String>,
}

struct CsvExtractor {
    picks: Vec<usize>,
}

impl MessageDecoder for CsvDecoder {
    fn numeric_fields(&self, _sample: Option<&[u8]>) -> Result<Vec<String>, DecodeError> {
        Ok(self.columns.clone())
    }
    fn compile(&self, paths: &[String]) -> Result<Box<dyn FieldExtractor>, DecodeError> {
        let picks = paths
            .iter()
            .map(|p| {
                self.columns
                    .iter()
                    .position(|c| c == p)
                    .ok_or_else(|| DecodeError::FieldNotFound {
                        field: p.clone(),
                        available: self.columns.clone(),
                    })
            })
            .collect::<Result<_, _>>()?;
        Ok(Box::new(CsvExtractor { picks }))
    }
}

impl FieldExtractor for CsvExtractor {
    fn extract(&mut self, data: &[u8], out: &mut [Num]) -> Result<(), DecodeError> {
        let text = std::str::from_utf8(data).map_err(|e| DecodeError::Data(e.to_string()))?;
        let cells: Vec<&str> = text.split(',').collect();
        for (o, &i) in out.iter_mut().zip(&self.picks) {
            let v = cells
                .get(i)
                .and_then(|c| c.trim().parse::<f64>().ok())
                .ok_or_else(|| DecodeError::Data(format!("no number in column {i}: {text:?}")))?;
            *o = Num::F64(v);
        }
        Ok(())
    }
}

fn csv_factory(_name: &str, schema: &[u8]) -> Result<Box<dyn MessageDecoder>, DecodeError> {
    let text = std::str::from_utf8(schema).map_err(|e| DecodeError::Schema(e.to_string()))?;
    Ok(Box::new(CsvDecoder {
        columns: text.split(',').map(|c| c.trim().to_string()).collect(),
    }))
}

#[test]
fn a_registered_decoder_reads_signals_and_shows_in_inspect() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("csv.mcap");
    let mut w = McapFileWriter::create(&path, &WriterOptions::default()).unwrap();
    let schema = SchemaDef {
        name: "rig/TempRate",
        encoding: "x-csv-columns",
        data: b"temperature,rate_dph",
    };
    let ch = w
        .add_channel("/rig/csv", "x-csv", Some(schema), &BTreeMap::new())
        .unwrap();
    for k in 0..50u64 {
        let msg = format!("{},{}", 20.0 + k as f64 * 0.1, 0.5 * k as f64);
        w.write(ch, k * 1_000_000_000, k * 1_000_000_000, msg.as_bytes())
            .unwrap();
    }
    w.finish().unwrap();

    // The built-in registry does not know the encoding.
    let builtin = inspect(&path, &InspectOptions::default()).unwrap();
    assert!(builtin.channels[0].fields.is_empty());
    assert!(builtin.channels[0].fields_note.is_some());

    let mut registry = DecoderRegistry::builtin();
    registry.register("x-csv", "x-csv-columns", csv_factory);
    let report = inspect_with(&path, &InspectOptions::default(), &registry).unwrap();
    assert_eq!(report.channels[0].fields, vec!["temperature", "rate_dph"]);

    let set = read_signals_with(
        &path,
        &[SignalSpec::new("rate", "/rig/csv", "rate_dph")],
        &ReadOptions::default(),
        &registry,
    )
    .unwrap();
    let v: Vec<f64> = set.get("rate").unwrap().frame["value"]
        .f64()
        .unwrap()
        .into_no_null_iter()
        .collect();
    assert_eq!(v.len(), 50);
    assert_eq!(v[10], 5.0);
}
