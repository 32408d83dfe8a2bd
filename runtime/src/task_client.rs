//! The task API's client side (`claimnav task submit|list`): a plain Zenoh session that asks
//! a lifelong coordinator over the JSON keys of [`claimnav_protocol::task_api`] — what any
//! outside system does, in any language.

use std::time::Duration;

use claimnav_protocol::task_api::{TaskEntry, TaskReply, TaskRequest, TaskStateWord, TaskStatus};

use crate::error::{Error, Result};
use crate::transport::{Bus, Transport};

/// Asks `key` once, with `payload`, until a reply comes or `wait` is over; the first reply's
/// text.
async fn ask(bus: &Bus, key: &str, payload: Option<String>, wait: Duration) -> Result<String> {
    let deadline = tokio::time::Instant::now() + wait;
    loop {
        let mut get = bus.session.get(key).timeout(Duration::from_millis(1000));
        if let Some(p) = &payload {
            get = get.payload(p.clone());
        }
        let replies = get
            .await
            .map_err(|e| Error::zenoh(format!("query {key}"), e))?;
        if let Ok(reply) = replies.recv_async().await {
            match reply.result() {
                Ok(sample) => {
                    return String::from_utf8(sample.payload().to_bytes().into_owned())
                        .map_err(|_| Error::Protocol(format!("{key}: a reply that is not text")));
                }
                Err(e) => {
                    let why = String::from_utf8_lossy(&e.payload().to_bytes()).into_owned();
                    return Err(Error::Protocol(format!("{key}: {why}")));
                }
            }
        }
        if tokio::time::Instant::now() >= deadline {
            return Err(Error::Timeout {
                what: format!("no answer on {key}"),
                after: wait,
                hint: " (is a `claimnav run --lifelong` coordinator reachable at --connect, with this --fleet?)".into(),
            });
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// Submits `req`; with `follow`, then calls `on_status` with every status change of the task
/// until it is done (a patrol: its first lap) or failed, or `follow_for` is over.
pub async fn submit(
    transport: &Transport,
    fleet: &str,
    req: &TaskRequest,
    wait: Duration,
    follow_for: Option<Duration>,
    on_status: &mut dyn FnMut(&TaskStatus),
) -> Result<(TaskReply, Option<TaskStateWord>)> {
    let bus = Bus::open(transport, fleet).await?;
    // Subscribed before submitting: the task's first changes come right after the reply.
    let status_sub = bus.subscribe(&bus.keys.task_status_all()).await?;
    let body = serde_json::to_string(req).map_err(|e| Error::Protocol(e.to_string()))?;
    let text = ask(&bus, &bus.keys.task_submit(), Some(body), wait).await?;
    let reply: TaskReply = serde_json::from_str(&text).map_err(|e| {
        Error::Protocol(format!("a submission reply that is not one ({e}): {text}"))
    })?;
    let (TaskReply::Accepted { task_id }, Some(follow_for)) = (&reply, follow_for) else {
        bus.close().await;
        return Ok((reply, None));
    };
    let deadline = tokio::time::Instant::now() + follow_for;
    let mut last = None;
    loop {
        tokio::select! {
            s = status_sub.recv_async() => {
                let Ok(s) = s else { break };
                let Ok(st) = serde_json::from_slice::<TaskStatus>(&s.payload().to_bytes()) else { continue };
                if st.task_id != *task_id {
                    continue;
                }
                on_status(&st);
                last = Some(st.state);
                if matches!(st.state, TaskStateWord::Done | TaskStateWord::Failed) {
                    break;
                }
            }
            () = tokio::time::sleep_until(deadline) => break,
        }
    }
    bus.close().await;
    Ok((reply, last))
}

/// Every task the coordinator knows.
pub async fn list(transport: &Transport, fleet: &str, wait: Duration) -> Result<Vec<TaskEntry>> {
    let bus = Bus::open(transport, fleet).await?;
    let text = ask(&bus, &bus.keys.task_list(), None, wait).await?;
    bus.close().await;
    serde_json::from_str(&text)
        .map_err(|e| Error::Protocol(format!("a task list that is not one ({e}): {text}")))
}
