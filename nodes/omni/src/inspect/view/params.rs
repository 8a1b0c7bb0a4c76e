//! Foxglove's Parameters panel on the nodes' runtime parameters: a get is a query of
//! `param/**` (or of each name asked), a set a set query of that node, as `omni param` makes
//! them ([`omni_runtime::params::client`], one implementation), so the node checks the value
//! and the router's policy decides who may. A refusal is an error status to the client that
//! asked, naming the parameter and the rule. Changes, whoever made them, come back on
//! `log/param` and are published to every client ([`change_to_parameter`]).
//!
//! Names are the nodes' full names (`controller.gains.k_rho`).

use std::time::Duration;

use foxglove::websocket::{
    AnyClient, GetParametersResponder, Parameter, ParameterHandler, ParameterValue,
    SetParametersResponder,
};
use omni_mecanum::params::Param;
use omni_protocol::ParamChange;
use omni_runtime::params::client;
use serde_json::Value;

/// How long a node has to answer.
const WAIT: Duration = Duration::from_secs(2);

pub struct Parameters {
    pub session: zenoh::Session,
    pub robot: String,
    pub runtime: tokio::runtime::Handle,
}

impl ParameterHandler for Parameters {
    fn get(
        &self,
        client: AnyClient,
        names: Vec<String>,
        _request_id: Option<String>,
        responder: GetParametersResponder,
    ) {
        let (session, robot) = (self.session.clone(), self.robot.clone());
        self.runtime.spawn(async move {
            let params = if names.is_empty() {
                client::list(&session, &robot, None, WAIT).await.unwrap_or_else(|e| {
                    client.send_error(format!("parameters: {e:#}"));
                    Vec::new()
                })
            } else {
                let mut params = Vec::new();
                for name in &names {
                    match client::get(&session, &robot, name, WAIT).await {
                        Ok(p) => params.push(p),
                        Err(e) => client.send_warning(format!("{name}: {e:#}")),
                    }
                }
                params
            };
            responder.respond(params.iter().filter_map(to_parameter).collect());
        });
    }

    fn set(
        &self,
        client: AnyClient,
        parameters: Vec<Parameter>,
        _request_id: Option<String>,
        responder: SetParametersResponder,
    ) {
        let (session, robot) = (self.session.clone(), self.robot.clone());
        self.runtime.spawn(async move {
            let mut applied = Vec::new();
            for p in parameters {
                let Some(value) = p.value.as_ref().map(to_json) else {
                    client.send_error(format!(
                        "{}: no value to set (parameters cannot be deleted)",
                        p.name
                    ));
                    continue;
                };
                match client::set(&session, &robot, &p.name, &value, WAIT).await {
                    Ok(set) => applied.extend(to_parameter(&set.param)),
                    Err(e) => client.send_error(format!("{e:#}")),
                }
            }
            responder.respond(applied);
        });
    }
}

/// A parameter as Foxglove shows it; `None` for what it has no form for (a table, a null).
pub fn to_parameter(p: &Param) -> Option<Parameter> {
    json_parameter(&p.name, &p.value)
}

/// A change on `log/param`, for every client subscribed to it.
pub fn change_to_parameter(change: &ParamChange) -> Option<Parameter> {
    let value: Value = serde_json::from_str(&change.value).ok()?;
    json_parameter(&change.name, &value)
}

fn json_parameter(name: &str, value: &Value) -> Option<Parameter> {
    Some(match value {
        Value::Bool(b) => Parameter::bool(name, *b),
        Value::Number(n) if n.is_f64() => Parameter::float64(name, n.as_f64()?),
        Value::Number(n) => Parameter::integer(name, n.as_i64()?),
        Value::String(s) => Parameter::string(name, s.as_str()),
        Value::Array(items) if items.iter().all(Value::is_number) => {
            Parameter::float64_array(name, items.iter().filter_map(Value::as_f64))
        }
        _ => return None,
    })
}

/// What a client sent, as the JSON a node's table takes.
pub fn to_json(value: &ParameterValue) -> Value {
    match value {
        ParameterValue::Integer(i) => Value::from(*i),
        ParameterValue::Float64(f) => Value::from(*f),
        ParameterValue::Bool(b) => Value::from(*b),
        ParameterValue::String(s) => Value::from(s.as_str()),
        ParameterValue::Array(items) => Value::Array(items.iter().map(to_json).collect()),
        ParameterValue::Dict(map) => {
            Value::Object(map.iter().map(|(k, v)| (k.clone(), to_json(v))).collect())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn param(name: &str, value: Value) -> Param {
        Param { name: name.into(), value, read_only: false }
    }

    #[test]
    fn values_keep_their_type_both_ways() {
        let p = to_parameter(&param("controller.gains.k_rho", Value::from(4.0))).unwrap();
        assert_eq!(p.value, Some(ParameterValue::Float64(4.0)));
        assert_eq!(to_json(p.value.as_ref().unwrap()), Value::from(4.0));
        let p = to_parameter(&param("controller.pose_timeout_ticks", Value::from(3))).unwrap();
        assert_eq!(p.value, Some(ParameterValue::Integer(3)));
        let p = to_parameter(&param("controller.settle", Value::from(true))).unwrap();
        assert_eq!(p.value, Some(ParameterValue::Bool(true)));
        let p = to_parameter(&param("a.mode", Value::from("boost"))).unwrap();
        assert_eq!(to_json(p.value.as_ref().unwrap()), Value::from("boost"));
        assert!(to_parameter(&param("a.b", Value::Null)).is_none());
    }

    #[test]
    fn a_change_is_its_new_value() {
        let change = ParamChange::new("controller", "controller.limits.v_max_m_s", "0.1", "0.3");
        let p = change_to_parameter(&change).unwrap();
        assert_eq!(p.name, "controller.limits.v_max_m_s");
        assert_eq!(p.value, Some(ParameterValue::Float64(0.1)));
    }
}
