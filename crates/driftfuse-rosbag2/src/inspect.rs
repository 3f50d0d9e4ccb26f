//! What a bag holds, topic by topic: type, count, time span, where its definition comes from
//! and the numeric field paths a pipeline can name (`driftfuse inspect BAG`).

use driftfuse_mcap::decode::DecoderRegistry;
use serde::Serialize;

use crate::{channel_of, Bag, BagError};

/// One topic of [`BagReport`].
#[derive(Debug, Clone, Serialize)]
pub struct TopicReport {
    /// Topic name.
    pub topic: String,
    /// Message type as the bag writes it.
    pub type_name: String,
    /// Serialization format.
    pub serialization_format: String,
    /// Messages.
    pub messages: u64,
    /// First and last receive time, ns.
    pub start_ns: Option<i64>,
    /// Last receive time, ns.
    pub end_ns: Option<i64>,
    /// Mean message rate over the span, Hz.
    pub rate_hz: Option<f64>,
    /// Where the definition comes from (`the bag`, a `.msg` path, `built in`), or none.
    pub definition: Option<String>,
    /// Why there is no definition, or why the first message did not decode with it.
    pub problem: Option<String>,
    /// Numeric field paths (empty without a definition).
    pub fields: Vec<String>,
}

/// What [`inspect`] finds.
#[derive(Debug, Clone, Serialize)]
pub struct BagReport {
    /// The bag.
    pub path: String,
    /// Its data files, in reading order.
    pub files: Vec<String>,
    /// The ROS distribution the recorder named, if any.
    pub ros_distro: Option<String>,
    /// Every topic.
    pub topics: Vec<TopicReport>,
}

/// Lists the bag's topics with their numeric fields: each topic's definition is resolved and
/// its first message decoded with it, so a definition that does not match the data shows here
/// as a `problem` rather than in the middle of a run.
///
/// # Errors
/// [`BagError::Sqlite`] reading the first messages.
pub fn inspect(bag: &Bag, registry: &DecoderRegistry) -> Result<BagReport, BagError> {
    let mut topics = Vec::new();
    for (k, t) in bag.topics().iter().enumerate() {
        let (resolved, mut problem) = match bag.definition(t) {
            Ok(r) => (Some(r), None),
            Err(e) => (None, Some(e.to_string())),
        };
        let definition = resolved.as_ref().map(|r| r.source.to_string());
        let mut fields = Vec::new();
        if resolved.is_some() {
            let ch = channel_of(bag, k, resolved)?;
            let sample = bag.first_message(k)?;
            match registry.decoder_for(&ch) {
                None => problem = Some(format!("no decoder for {}", ch.message_encoding)),
                Some(Err(e)) => problem = Some(e.to_string()),
                Some(Ok(d)) => match d.numeric_fields(sample.as_deref()) {
                    Ok(f) => fields = f,
                    Err(e) => problem = Some(format!("the first message does not decode: {e}")),
                },
            }
        }
        let rate_hz = t.span_ns.and_then(|(a, b)| {
            (b > a && t.messages > 1).then(|| (t.messages - 1) as f64 / ((b - a) as f64 * 1e-9))
        });
        topics.push(TopicReport {
            topic: t.name.clone(),
            type_name: t.type_name.clone(),
            serialization_format: t.serialization_format.clone(),
            messages: t.messages,
            start_ns: t.span_ns.map(|s| s.0),
            end_ns: t.span_ns.map(|s| s.1),
            rate_hz,
            definition,
            problem,
            fields,
        });
    }
    Ok(BagReport {
        path: bag.path().display().to_string(),
        files: bag
            .files()
            .iter()
            .map(|f| f.display().to_string())
            .collect(),
        ros_distro: bag.ros_distro().map(str::to_string),
        topics,
    })
}
