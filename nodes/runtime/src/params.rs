//! Runtime parameters on Zenoh: a node's [`ParamTable`] answered on queryables, its changes
//! handed to the node's loop and published on `log/param`.
//!
//! Keys (protocol/WIRE.md, "Runtime parameters"):
//! * `omni/<robot>/param/<node>/<path>`: a get. A query on a wildcard (`param/**`,
//!   `param/controller/*`) gets one reply per parameter, each on its own key; a query on one
//!   name (a full path, or the unique end of one: `param/controller/k_rho`) gets that one, or
//!   an error reply saying why not. Replies are a [`Param`] as JSON.
//! * `omni/<robot>/param/<node>/<path>/@set`: a set, the new value as JSON text in the query's
//!   payload. The reply is a [`ParamSet`] as JSON, or an error reply saying what was wrong. A
//!   `@` chunk matches no wildcard, so no list or get ever reaches a set, and the router's
//!   policy can allow gets to everyone and sets to the operator only (configs/zenoh/*.json5).
//!
//! The queryables run on their own task, so a get is answered while the node steps; a set is
//! applied to the table there and the new config reaches the node's loop through
//! [`Params::changed`] (cancel-safe: one arm of the loop's `select!`), which uses it from its
//! next step.

use anyhow::{Result, anyhow};
use omni_mecanum::config::Validate;
use omni_mecanum::params::{Param, ParamTable};
use omni_protocol::ParamChange;
use omni_protocol::keys::PREFIX;
use serde::Serialize;
use serde::de::DeserializeOwned;
use tokio::sync::watch;
use tracing::{info, warn};
use zenoh::bytes::Encoding;
use zenoh::key_expr::KeyExpr;
use zenoh::query::Query;

use crate::Node;
use crate::pubsub::Publisher;

/// The chunk after a parameter's path that makes a query a set.
pub const SET_CHUNK: &str = "@set";

/// `omni/<robot>/param/<node>`: the parameters of `node` live under it.
pub fn node_prefix(robot: &str, node: &str) -> String {
    format!("{PREFIX}/{robot}/param/{node}")
}

/// The key of a set of `name` (`gains.k_rho`, or its unique end) on `node`.
pub fn set_key(robot: &str, node: &str, name: &str) -> String {
    format!("{}/{name}/{SET_CHUNK}", node_prefix(robot, node))
}

/// The node's side: new configs, as sets are applied.
pub struct Params<T> {
    rx: watch::Receiver<T>,
    task: tokio::task::JoinHandle<()>,
}

impl<T: Clone> Params<T> {
    /// The config after the next applied set; `None` once the queryables are gone (the select
    /// arm is then disabled). Cancel-safe.
    pub async fn changed(&mut self) -> Option<T> {
        self.rx.changed().await.ok()?;
        Some(self.rx.borrow_and_update().clone())
    }
}

impl<T> Drop for Params<T> {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// Declares `table`'s queryables for `node` and answers them until the returned [`Params`] is
/// dropped.
pub async fn serve<T>(node: &Node, table: ParamTable<T>) -> Result<Params<T>>
where
    T: Serialize + DeserializeOwned + Validate + Clone + Send + Sync + 'static,
{
    let prefix = node_prefix(node.robot().as_str(), table.node());
    let session = node.session();
    let declare = |key: String| async move {
        session
            .declare_queryable(key.clone())
            .await
            .map_err(|e| anyhow!("cannot declare the queryable {key}: {e}"))
    };
    let gets = declare(format!("{prefix}/**")).await?;
    let sets = declare(format!("{prefix}/*/{SET_CHUNK}")).await?;
    let changes = node.publisher::<ParamChange>().await?;
    let (tx, rx) = watch::channel(table.config().clone());
    let mut server = Server { prefix, table, tx, changes };
    let task = tokio::spawn(async move {
        loop {
            tokio::select! {
                Ok(query) = gets.recv_async() => server.get(query).await,
                Ok(query) = sets.recv_async() => server.set(query).await,
                else => break,
            }
        }
    });
    Ok(Params { rx, task })
}

struct Server<T> {
    prefix: String,
    table: ParamTable<T>,
    tx: watch::Sender<T>,
    changes: Publisher<ParamChange>,
}

impl<T: Serialize + DeserializeOwned + Validate + Clone> Server<T> {
    fn key_of(&self, param: &Param) -> Option<KeyExpr<'static>> {
        let path = param.name.strip_prefix(self.table.node())?.strip_prefix('.')?;
        KeyExpr::try_from(format!("{}/{path}", self.prefix)).ok()
    }

    async fn get(&self, query: Query) {
        let asked = query.key_expr().clone();
        let name = asked.as_str().strip_prefix(&self.prefix).and_then(|s| s.strip_prefix('/'));
        let wildcard = asked.as_str().contains('*') || asked.as_str().contains('$');
        if wildcard {
            for param in self.table.list() {
                if let Some(key) = self.key_of(&param).filter(|k| k.intersects(&asked)) {
                    reply_json(&query, key, &param).await;
                }
            }
            return;
        }
        let Some(name) = name else { return };
        match self.table.get(name) {
            Ok(param) => {
                let key = self.key_of(&param).filter(|k| k == &asked).unwrap_or(asked.clone());
                reply_json(&query, key, &param).await;
            }
            Err(e) => reply_err(&query, &e).await,
        }
    }

    async fn set(&mut self, query: Query) {
        let asked = query.key_expr().as_str().to_owned();
        let name = asked
            .strip_prefix(&self.prefix)
            .and_then(|s| s.strip_prefix('/'))
            .and_then(|s| s.strip_suffix(SET_CHUNK))
            .and_then(|s| s.strip_suffix('/'))
            .unwrap_or_default()
            .to_owned();
        let text = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
        let value = std::str::from_utf8(&text)
            .map_err(|_| "the value is not UTF-8 text".to_owned())
            .and_then(|t| {
                serde_json::from_str::<serde_json::Value>(t)
                    .map_err(|e| format!("the value {t:?} is not JSON ({e})"))
            });
        let result = match value {
            Ok(value) => self.table.set(&name, value).map_err(|e| e.to_string()),
            Err(why) => Err(format!("{}.{name}: {why}; nothing changed", self.table.node())),
        };
        match result {
            Ok(set) => {
                info!(param = %set.param.name, value = %set.param.value, previous = %set.previous, "parameter set");
                self.tx.send_replace(self.table.config().clone());
                reply_json(&query, query.key_expr().clone(), &set).await;
                let change = ParamChange::new(
                    self.table.node(),
                    &set.param.name,
                    &set.param.value.to_string(),
                    &set.previous.to_string(),
                );
                if let Err(e) = self.changes.put(change).await {
                    warn!("cannot publish the change of {} on log/param: {e:#}", set.param.name);
                }
            }
            Err(why) => {
                warn!(key = %asked, "parameter not set: {why}");
                reply_err(&query, &why).await;
            }
        }
    }
}

async fn reply_json(query: &Query, key: KeyExpr<'static>, body: &impl Serialize) {
    let Ok(json) = serde_json::to_vec(body) else { return };
    if let Err(e) = query.reply(key, json).encoding(Encoding::APPLICATION_JSON).await {
        warn!("cannot reply to the parameter query {}: {e}", query.key_expr());
    }
}

async fn reply_err(query: &Query, why: &impl ToString) {
    if let Err(e) = query.reply_err(why.to_string()).await {
        warn!("cannot reply to the parameter query {}: {e}", query.key_expr());
    }
}

/// The requester's side (`omni param`, `omni view`): `name` is full, the node first
/// (`controller.gains.k_rho`, `controller.k_rho`).
pub mod client {
    use std::time::Duration;

    use anyhow::{Result, anyhow, bail};
    use omni_mecanum::params::{Param, ParamSet};
    use zenoh::query::{ConsolidationMode, QueryTarget};

    use super::{node_prefix, set_key};

    /// `controller.gains.k_rho` -> (`controller`, `gains.k_rho`).
    pub fn split(name: &str) -> Result<(&str, &str)> {
        match name.split_once('.') {
            Some((node, path)) if !node.is_empty() && !path.is_empty() => Ok((node, path)),
            _ => bail!("parameter {name:?}: expected NODE.NAME (controller.gains.k_rho)"),
        }
    }

    /// Every parameter of `node` (every node's when `None`) that answers within `timeout`,
    /// sorted by name.
    pub async fn list(
        session: &zenoh::Session,
        robot: &str,
        node: Option<&str>,
        timeout: Duration,
    ) -> Result<Vec<Param>> {
        let key = format!("{}/**", node_prefix(robot, node.unwrap_or("*")));
        let mut params: Vec<Param> = ask(session, &key, None, timeout)
            .await?
            .into_iter()
            .filter_map(|r| r.ok().and_then(|body| serde_json::from_slice(&body).ok()))
            .collect();
        params.sort_by(|a, b| a.name.cmp(&b.name));
        params.dedup_by(|a, b| a.name == b.name);
        Ok(params)
    }

    /// One parameter; its node's error when it has none of that name.
    pub async fn get(
        session: &zenoh::Session,
        robot: &str,
        name: &str,
        timeout: Duration,
    ) -> Result<Param> {
        let (node, path) = split(name)?;
        let key = format!("{}/{path}", node_prefix(robot, node));
        let body = one(ask(session, &key, None, timeout).await?, robot, node)?;
        serde_json::from_slice(&body)
            .map_err(|e| anyhow!("{node} answered {key} with garbage: {e}"))
    }

    /// Sets one parameter; the node's reason when it refuses.
    pub async fn set(
        session: &zenoh::Session,
        robot: &str,
        name: &str,
        value: &serde_json::Value,
        timeout: Duration,
    ) -> Result<ParamSet> {
        let (node, path) = split(name)?;
        let key = set_key(robot, node, path);
        let body = one(ask(session, &key, Some(value.to_string()), timeout).await?, robot, node)?;
        serde_json::from_slice(&body)
            .map_err(|e| anyhow!("{node} answered {key} with garbage: {e}"))
    }

    /// The node answered, and refused: what was wrong, in its words.
    #[derive(Debug, Clone, PartialEq, thiserror::Error)]
    #[error("{0}")]
    pub struct Refused(pub String);

    fn one(replies: Vec<Result<Vec<u8>, String>>, robot: &str, node: &str) -> Result<Vec<u8>> {
        match replies.into_iter().next() {
            Some(Ok(body)) => Ok(body),
            Some(Err(why)) => Err(Refused(why).into()),
            None => Err(anyhow!(
                "no answer from {node} on robot {robot}: is it running (omni topics), and may \
                 this user ask it (docs/DEPLOY.md, the policy)?"
            )),
        }
    }

    async fn ask(
        session: &zenoh::Session,
        key: &str,
        payload: Option<String>,
        timeout: Duration,
    ) -> Result<Vec<Result<Vec<u8>, String>>> {
        let mut get = session
            .get(key)
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(timeout);
        if let Some(p) = payload {
            get = get.payload(p);
        }
        let replies = get.await.map_err(|e| anyhow!("query {key} failed: {e}"))?;
        let mut out = Vec::new();
        while let Ok(reply) = replies.recv_async().await {
            out.push(match reply.result() {
                Ok(sample) => Ok(sample.payload().to_bytes().into_owned()),
                Err(err) => Err(String::from_utf8_lossy(&err.payload().to_bytes()).into_owned()),
            });
        }
        Ok(out)
    }
}
