//! What a viewer may ask of a live run: a fault now, through the service [`FAULT_SERVICE`]
//! (JSON `{"fault": "kill:RF1"}`, the `--fault` syntax without its time, answered with the
//! fault's record or an error), taken to the run's control channel as `formation fault`'s
//! requests are ([`crate::run::control`]); and the scenario's values, as read-only parameters.

use crate::run::control::{Request, Wire};
use foxglove::websocket::service::{Service, ServiceSchema};
use foxglove::websocket::{
    AnyClient, GetParametersResponder, Parameter, ParameterHandler, SetParametersResponder,
};
use foxglove::Schema;
use std::sync::{mpsc, Arc, Mutex};

/// The name of the fault service.
pub const FAULT_SERVICE: &str = "/formation/fault";

const REQUEST_SCHEMA: &str = r#"{"title":"FaultRequest","type":"object","properties":{"fault":{"type":"string","description":"kill:RF1, stop:RL+2s, stop:RL, cont:RL or delay:RV2+1s=30ms: now"}},"required":["fault"]}"#;
const RESPONSE_SCHEMA: &str = r#"{"title":"FaultResponse","type":"object","properties":{"record":{"type":"object","description":"the fault's record as summary.json will list it, with the tick it went out at"}}}"#;

/// Where a viewer's faults go: the run's control channel once a distributed run has one;
/// none in process, or once the run is over.
#[derive(Clone, Default)]
pub struct FaultRoute(Arc<Mutex<Route>>);

#[derive(Default)]
enum Route {
    /// A run in process: no participant to fault.
    #[default]
    InProcess,
    Open(mpsc::Sender<Request>),
    Over,
}

impl std::fmt::Debug for FaultRoute {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("FaultRoute")
    }
}

impl FaultRoute {
    /// From now on faults go to `to`.
    pub fn open(&self, to: mpsc::Sender<Request>) {
        if let Ok(mut r) = self.0.lock() {
            *r = Route::Open(to);
        }
    }

    /// The run is over: faults are refused.
    pub fn close(&self) {
        if let Ok(mut r) = self.0.lock() {
            *r = Route::Over;
        }
    }

    /// Asks for the fault of request `payload`: the answer's JSON, or why not.
    fn ask(&self, payload: &[u8]) -> Result<Vec<u8>, String> {
        let wire: Wire = serde_json::from_slice(payload)
            .map_err(|e| format!("not a request ({e}): send {{\"fault\": \"kill:RF1\"}}"))?;
        let to = match &*self.0.lock().map_err(|_| "the run is over".to_string())? {
            Route::Open(to) => to.clone(),
            Route::InProcess => {
                return Err(
                    "this run is in process (--mode inproc): it has no participant \
                            to fault"
                        .into(),
                )
            }
            Route::Over => return Err("the run is over".into()),
        };
        let record = Request::ask(&to, wire.fault)?;
        serde_json::to_vec(&serde_json::json!({ "record": record })).map_err(|e| e.to_string())
    }

    /// The fault service, answering on a thread of the server's blocking pool (an answer
    /// waits for the run's next look).
    pub fn service(&self) -> Service {
        let schema = ServiceSchema::new("formation/Fault")
            .with_request(
                "json",
                Schema::new(
                    "formation.FaultRequest",
                    "jsonschema",
                    REQUEST_SCHEMA.as_bytes(),
                ),
            )
            .with_response(
                "json",
                Schema::new(
                    "formation.FaultResponse",
                    "jsonschema",
                    RESPONSE_SCHEMA.as_bytes(),
                ),
            );
        let route = self.clone();
        Service::builder(FAULT_SERVICE, schema)
            .blocking_handler_fn(move |req| route.ask(req.payload()))
    }
}

/// Every number, flag and text of the scenario, by its dotted path (`leader.gains.kp`,
/// `followers.0.l`), as the scenario file names them.
pub fn parameters_of(s: &formation_tasks::scenario::Scenario) -> Vec<Parameter> {
    let mut out = Vec::new();
    if let Ok(v) = serde_json::to_value(s) {
        flatten("", &v, &mut out);
    }
    out
}

fn flatten(path: &str, v: &serde_json::Value, out: &mut Vec<Parameter>) {
    use serde_json::Value;
    let join = |k: &str| match path {
        "" => k.to_string(),
        p => format!("{p}.{k}"),
    };
    match v {
        Value::Object(m) => m.iter().for_each(|(k, v)| flatten(&join(k), v, out)),
        Value::Array(a) => a
            .iter()
            .enumerate()
            .for_each(|(i, v)| flatten(&join(&i.to_string()), v, out)),
        Value::Number(n) => match n.as_i64() {
            Some(i) => out.push(Parameter::integer(path, i)),
            None => out.push(Parameter::float64(path, n.as_f64().unwrap_or(f64::NAN))),
        },
        Value::Bool(b) => out.push(Parameter::bool(path, *b)),
        Value::String(t) => out.push(Parameter::string(path, t.clone())),
        Value::Null => {}
    }
}

/// The scenario's values, which a viewer may read and not change.
pub struct ReadOnly(pub Vec<Parameter>);

impl ParameterHandler for ReadOnly {
    fn get(
        &self,
        _: AnyClient,
        names: Vec<String>,
        _: Option<String>,
        responder: GetParametersResponder,
    ) {
        let values = self
            .0
            .iter()
            .filter(|p| names.is_empty() || names.contains(&p.name))
            .cloned()
            .collect();
        responder.respond(values);
    }

    fn set(
        &self,
        client: AnyClient,
        asked: Vec<Parameter>,
        _: Option<String>,
        responder: SetParametersResponder,
    ) {
        client.send_warning(
            "the scenario's parameters are read-only: change the scenario file and run again \
             (or fork the run)"
                .to_string(),
        );
        // the values unchanged
        let values = self
            .0
            .iter()
            .filter(|p| asked.iter().any(|a| a.name == p.name))
            .cloned()
            .collect();
        responder.respond(values);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scenario_is_flattened_into_dotted_names() {
        let (s, _) = crate::commands::run::load("circle", None).unwrap();
        let params = parameters_of(&s);
        let names: Vec<&str> = params.iter().map(|p| p.name.as_str()).collect();
        assert!(names.contains(&"dt"), "{names:?}");
        assert!(names.iter().any(|n| n.starts_with("leader.")), "{names:?}");
        assert!(
            names.iter().any(|n| n.starts_with("followers.0.")),
            "{names:?}"
        );
    }

    #[test]
    fn a_fault_asked_of_a_run_in_process_or_over_is_refused_with_the_reason() {
        let route = FaultRoute::default();
        let e = route.ask(br#"{"fault": "kill:RF1"}"#).unwrap_err();
        assert!(e.contains("in process"), "{e}");
        route.close();
        assert_eq!(
            route.ask(br#"{"fault": "kill:RF1"}"#).unwrap_err(),
            "the run is over"
        );
        let e = route.ask(b"garbage").unwrap_err();
        assert!(e.contains("not a request"), "{e}");
    }
}
