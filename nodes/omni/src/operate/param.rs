//! `omni param list|get|set`: the running nodes' parameters (`omni_runtime::params`).
//!
//! A set is checked by the node with the rules of its TOML file (a refusal names the parameter
//! and the rule, exit 2, and nothing changes), takes effect at the node's next step and is
//! published on `log/param`. `--write FILE` then stores the value the node took in the file
//! (toml_edit: every other byte kept), after checking the file still is a valid config of that
//! node.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result};
use omni_mecanum::params::{Param, parse_value};
use omni_runtime::CommonArgs;
use omni_runtime::params::client;

use crate::BadInput;
use crate::calibrate::robot_toml::write_atomically;

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub command: Command,
    /// How long to wait for the nodes to answer, seconds.
    #[arg(long, default_value_t = 2.0, value_name = "S", global = true)]
    pub wait: f64,
    #[command(flatten)]
    pub common: CommonArgs,
}

#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// Every parameter of every running node (or of NODE), with its value.
    List {
        /// A node's name: controller, estimator, simulator, motor-bridge.
        node: Option<String>,
        /// One JSON object per line.
        #[arg(long)]
        json: bool,
    },
    /// One parameter: NODE.NAME, the name in full (controller.gains.k_rho) or its unique end
    /// (controller.k_rho).
    Get { name: String },
    /// Sets one parameter, checked by the node's rules; from its next step on.
    Set {
        name: String,
        /// JSON (1.5, -2, true, "boost") or a bare word (boost).
        #[arg(allow_hyphen_values = true)]
        value: String,
        /// Also store it in this TOML file (the node's config file), every other byte kept.
        #[arg(long, value_name = "FILE")]
        write: Option<PathBuf>,
    },
}

pub fn run(args: Args) -> Result<()> {
    omni_runtime::logging::init();
    super::drive::check_wait(args.wait)?;
    let timeout = Duration::from_secs_f64(args.wait);
    let robot = args.common.robot.as_str().to_owned();
    omni_runtime::block_on(async move {
        let session = crate::inspect::live::open_session(&args.common.zenoh).await?;
        let result = match args.command {
            Command::List { node, json } => {
                let params = client::list(&session, &robot, node.as_deref(), timeout).await?;
                if params.is_empty() {
                    let who = node.map_or("no node".to_owned(), |n| format!("no node {n:?}"));
                    anyhow::bail!("{who} of robot {robot} answered within {} s", args.wait);
                }
                print_params(&params, json);
                Ok(())
            }
            Command::Get { name } => {
                let param = client::get(&session, &robot, &name, timeout).await.map_err(refused)?;
                print_params(&[param], false);
                Ok(())
            }
            Command::Set { name, value, write } => {
                let value = parse_value(&value);
                let set =
                    client::set(&session, &robot, &name, &value, timeout).await.map_err(refused)?;
                println!("{} = {} (was {})", set.param.name, set.param.value, set.previous);
                match write {
                    Some(path) => write_param(&path, &set.param),
                    None => Ok(()),
                }
            }
        };
        let _ = session.close().await;
        result
    })?
}

/// A node's refusal is the user's input at fault: exit 2.
fn refused(e: anyhow::Error) -> anyhow::Error {
    match e.downcast::<client::Refused>() {
        Ok(why) => BadInput(why.0).into(),
        Err(e) => e,
    }
}

fn print_params(params: &[Param], json: bool) {
    let width = params.iter().map(|p| p.name.len()).max().unwrap_or(0);
    for p in params {
        if json {
            println!("{}", serde_json::to_string(p).unwrap_or_default());
        } else {
            let ro = if p.read_only { "  (read-only)" } else { "" };
            println!("{:width$}  {}{ro}", p.name, p.value);
        }
    }
}

/// Stores `param` (its value as the node took it) in `path`, which must stay a valid config
/// of that node.
fn write_param(path: &Path, param: &Param) -> Result<()> {
    let (node, key) = client::split(&param.name)?;
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {origin}"))?;
    let out = set_toml_value(&origin, &text, key, &param.value)?;
    check_config(node, &origin, &out).with_context(|| {
        format!(
            "{origin} would not be a valid {node} config; not written (the node has the new value)"
        )
    })?;
    write_atomically(path, &out)?;
    println!("wrote {key} = {} to {origin}", param.value);
    Ok(())
}

/// The config type of each node whose parameters are a file's keys.
fn check_config(node: &str, origin: &str, text: &str) -> Result<()> {
    use omni_mecanum::config::parse;
    match node {
        "controller" => parse::<omni_controller::ControllerParams>(origin, text).map(drop),
        "estimator" => parse::<omni_estimator::FilterConfig>(origin, text).map(drop),
        "simulator" => parse::<omni_simulator::PlantConfig>(origin, text).map(drop),
        _ => {
            return Err(BadInput(format!(
                "{node}'s parameters are not the keys of a file (the motor bridge's are its \
                 command-line options): --write stores only controller, estimator and \
                 simulator parameters"
            ))
            .into());
        }
    }
    .map_err(Into::into)
}

/// `text` with the dotted `key` set to `value`, every other byte kept (the comment after a
/// replaced value too); missing tables are added.
pub fn set_toml_value(
    origin: &str,
    text: &str,
    key: &str,
    value: &serde_json::Value,
) -> Result<String> {
    let mut doc: toml_edit::DocumentMut =
        text.parse().map_err(|e| BadInput(format!("{origin}: {e}")))?;
    let parts: Vec<&str> = key.split('.').collect();
    let (leaf, tables) =
        parts.split_last().ok_or_else(|| BadInput(format!("empty key for {origin}")))?;
    let mut table: &mut dyn toml_edit::TableLike = doc.as_table_mut();
    for part in tables {
        let item = table.entry(part).or_insert_with(|| {
            let mut t = toml_edit::Table::new();
            t.set_implicit(true);
            toml_edit::Item::Table(t)
        });
        table = item.as_table_like_mut().ok_or_else(|| {
            BadInput(format!("{origin}: {part} (in {key}) is a value, not a table"))
        })?;
    }
    let new = toml_value(value).ok_or_else(|| {
        BadInput(format!("{key} = {value}: TOML has no such value (null); not written"))
    })?;
    match table.get_mut(leaf).and_then(toml_edit::Item::as_value_mut) {
        Some(old) => {
            let decor = old.decor().clone();
            *old = new;
            *old.decor_mut() = decor;
        }
        None => {
            table.insert(leaf, toml_edit::Item::Value(new));
        }
    }
    Ok(doc.to_string())
}

fn toml_value(v: &serde_json::Value) -> Option<toml_edit::Value> {
    use serde_json::Value as J;
    Some(match v {
        J::Bool(b) => (*b).into(),
        J::Number(n) if n.is_i64() => n.as_i64()?.into(),
        J::Number(n) => n.as_f64()?.into(),
        J::String(s) => s.as_str().into(),
        J::Array(items) => {
            let mut a = toml_edit::Array::new();
            for item in items {
                a.push(toml_value(item)?);
            }
            a.into()
        }
        J::Object(map) => {
            let mut t = toml_edit::InlineTable::new();
            for (k, item) in map {
                t.insert(k, toml_value(item)?);
            }
            t.into()
        }
        J::Null => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = "# gains\ndt_s = 0.05 # 20 Hz\n\n[gains]\nk_rho = 4.0   # 1/s\nk_alpha = 4.0\n\n[limits]\nv_max_m_s = 0.30\n";

    #[test]
    fn a_value_is_replaced_and_every_other_byte_kept() {
        let v = serde_json::json!(1.5);
        let out = set_toml_value("c.toml", FILE, "gains.k_rho", &v).unwrap();
        assert_eq!(out, FILE.replace("k_rho = 4.0   # 1/s", "k_rho = 1.5   # 1/s"));
        let out = set_toml_value("c.toml", FILE, "dt_s", &serde_json::json!(2)).unwrap();
        assert_eq!(out, FILE.replace("dt_s = 0.05 # 20 Hz", "dt_s = 2 # 20 Hz"));
    }

    #[test]
    fn a_key_the_file_leaves_at_its_default_is_added() {
        let out =
            set_toml_value("c.toml", FILE, "limits.w_min_rad_s", &serde_json::json!(0.1)).unwrap();
        assert!(out.starts_with(FILE.trim_end()), "{out}");
        assert!(out.ends_with("v_max_m_s = 0.30\nw_min_rad_s = 0.1\n"), "{out}");
        let out =
            set_toml_value("c.toml", FILE, "braking.linear_m_s2", &serde_json::json!(0.5)).unwrap();
        assert!(out.contains("[braking]\nlinear_m_s2 = 0.5\n"), "{out}");
        let err = set_toml_value("c.toml", FILE, "dt_s.x", &serde_json::json!(1)).unwrap_err();
        assert!(err.to_string().contains("dt_s (in dt_s.x) is a value, not a table"), "{err}");
    }

    #[test]
    fn the_written_file_must_still_be_that_nodes_config() {
        let shipped = include_str!("../../../../configs/controller/default.toml");
        let out =
            set_toml_value("d.toml", shipped, "gains.k_rho", &serde_json::json!(1.5)).unwrap();
        check_config("controller", "d.toml", &out).unwrap();
        // The wrong node's file.
        assert!(check_config("estimator", "d.toml", &out).is_err());
        assert!(check_config("motor-bridge", "robot.toml", "").is_err());
    }
}
