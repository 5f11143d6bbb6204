//! What the run says (faults injected, deaths, restarts, warnings: the orchestrator's own
//! `tracing` lines at INFO and above) also goes to the live view's log, while one is open.

use super::track::Level;
use std::sync::{Mutex, Weak};

/// Where the lines go: a live view's queue of notes, and the tick it is at.
pub trait Listener: Send + Sync {
    fn note(&self, level: Level, text: String);
}

static LISTENER: Mutex<Option<Weak<dyn Listener>>> = Mutex::new(None);

/// From now on (until it is dropped) what the run says goes to `listener` too.
pub fn listen(listener: Weak<dyn Listener>) {
    if let Ok(mut l) = LISTENER.lock() {
        *l = Some(listener);
    }
}

/// The layer that hands each line to the listener.
pub struct Tap;

impl<S: tracing::Subscriber> tracing_subscriber::Layer<S> for Tap {
    fn on_event(&self, event: &tracing::Event<'_>, _: tracing_subscriber::layer::Context<'_, S>) {
        let Some(listener) = LISTENER.lock().ok().and_then(|l| l.as_ref()?.upgrade()) else {
            return;
        };
        struct Text(String);
        impl tracing::field::Visit for Text {
            fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
                if field.name() == "message" {
                    self.0.push_str(&format!("{value:?}"));
                }
            }
            fn record_str(&mut self, field: &tracing::field::Field, value: &str) {
                if field.name() == "message" {
                    self.0.push_str(value);
                }
            }
        }
        let mut text = Text(String::new());
        event.record(&mut text);
        let level = match *event.metadata().level() {
            tracing::Level::ERROR | tracing::Level::WARN => Level::Warning,
            _ => Level::Info,
        };
        listener.note(level, text.0);
    }
}
