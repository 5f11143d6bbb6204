//! The recording's Foxglove channels: each tick drawn as the live view draws it
//! ([`crate::view`]), on Foxglove's protobuf schemas, so the recording opens in Foxglove with
//! the same layout as a live run; the paths every [`PATHS_EVERY`] ticks and at the last.

use crate::view::draw::Drawing;
use crate::view::errors::RobotErrors;
use crate::view::seen::Seen;
use crate::view::track::{Level, Note, Track};
use crate::view::{log_of, LOG, PATHS, SCENE, TRANSFORMS};
use formation_tasks::record::Frame;
use formation_tasks::scenario::Scenario;
use foxglove::messages::{FrameTransforms, Log, SceneUpdate};
use foxglove::{Encode, Schema};

/// A recording's paths are written every this many ticks (and at the last).
pub const PATHS_EVERY: u64 = 100;

/// One message of a Foxglove channel: its topic, tick and protobuf bytes.
pub struct Drawn {
    pub topic: String,
    pub tick: u64,
    pub bytes: Vec<u8>,
}

/// How a recording draws its ticks.
pub struct Views {
    drawing: Drawing,
    track: Track,
}

fn encode<T: Encode>(m: &T) -> std::io::Result<Vec<u8>> {
    let mut buf = Vec::with_capacity(m.encoded_len().unwrap_or(256));
    m.encode(&mut buf)
        .map_err(|e| std::io::Error::other(format!("encoding a Foxglove message: {e}")))?;
    Ok(buf)
}

fn schema_of<T: Encode>() -> Option<Schema> {
    T::get_schema()
}

impl Views {
    pub fn new(s: &Scenario) -> Self {
        Self {
            drawing: Drawing::new(s),
            track: Track::new(s),
        }
    }

    /// Every Foxglove channel of a run with `followers` followers, with its schema.
    pub fn channels(followers: usize) -> Vec<(String, Option<Schema>)> {
        let robots = std::iter::once("RL".to_string())
            .chain((1..=followers).map(|i| format!("RV{i}")))
            .chain((1..=followers).map(|i| format!("RF{i}")));
        let mut all = vec![
            (TRANSFORMS.to_string(), schema_of::<FrameTransforms>()),
            (SCENE.to_string(), schema_of::<SceneUpdate>()),
            (PATHS.to_string(), schema_of::<SceneUpdate>()),
            (LOG.to_string(), schema_of::<Log>()),
        ];
        all.extend(robots.map(|r| (RobotErrors::topic(&r), schema_of::<RobotErrors>())));
        all
    }

    /// The messages that draw frame `f`, and the log lines of the contacts it began or ended.
    pub fn draw(&mut self, f: &Frame<'_>) -> std::io::Result<Vec<Drawn>> {
        let seen = Seen::of(f);
        let notes = self.track.add(&seen);
        let k = seen.tick;
        let one = |topic: &str, bytes| Drawn {
            topic: topic.to_string(),
            tick: k,
            bytes,
        };
        let mut out = vec![
            one(TRANSFORMS, encode(&self.drawing.transforms(&seen))?),
            one(SCENE, encode(&self.drawing.scene(&seen))?),
        ];
        for e in self.drawing.errors(&seen) {
            out.push(one(&RobotErrors::topic(&e.robot), encode(&e)?));
        }
        let last = f.clock().is_some_and(|t| t.last == 1);
        if k.is_multiple_of(PATHS_EVERY) || last {
            out.push(one(PATHS, encode(&self.drawing.paths(&self.track, &seen))?));
        }
        for n in notes {
            out.push(self.note(&n)?);
        }
        Ok(out)
    }

    /// A log line of the run.
    pub fn note(&self, n: &Note) -> std::io::Result<Drawn> {
        Ok(Drawn {
            topic: LOG.to_string(),
            tick: n.tick,
            bytes: encode(&log_of(n, self.drawing.dt))?,
        })
    }

    /// A log line of `text` at `tick`.
    pub fn line(&self, tick: u64, warning: bool, text: &str) -> std::io::Result<Drawn> {
        self.note(&Note {
            tick,
            level: if warning { Level::Warning } else { Level::Info },
            text: text.to_string(),
        })
    }
}
