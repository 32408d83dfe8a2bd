//! `claimnav task submit|list`: the task API's command-line client (docs/task-api.md).

use std::process::ExitCode;
use std::time::Duration;

use anyhow::{Result, bail};
use claimnav_protocol::task_api::{TaskReply, TaskRequest, TaskStateWord};

use crate::args::{TaskClientArgs, TaskCommand, TaskSubmitArgs};
use crate::emit;

pub fn run(c: TaskCommand) -> Result<ExitCode> {
    match c {
        TaskCommand::Submit(a) => submit(a),
        TaskCommand::List(a) => list(a),
    }
}

fn transport(a: &TaskClientArgs) -> Result<(claimnav_runtime::Transport, Duration)> {
    if !(a.wait_s.is_finite() && a.wait_s > 0.0) {
        bail!(
            "--wait-s must be a positive number of seconds, not {}",
            a.wait_s
        );
    }
    Ok((
        claimnav_runtime::Transport {
            listen: vec![],
            connect: a.connect.clone(),
            mode: a.mode,
            faults: None,
            tls: crate::args::tls_of(a.tls.as_deref(), claimnav_protocol::acl::Identity::Operator)?,
        },
        Duration::from_secs_f64(a.wait_s),
    ))
}

fn submit(a: TaskSubmitArgs) -> Result<ExitCode> {
    let (t, wait) = transport(&a.client)?;
    let req = TaskRequest {
        stations: match &a.goal {
            Some(g) => vec![g.clone()],
            None => a.stations.clone(),
        },
        dwell_s: a.dwell_s,
        robot: a.robot,
        priority: a.priority,
        earliest_s: a.earliest_s,
        patrol: a.patrol,
    };
    if let Err(why) = req.validate() {
        bail!("{why}");
    }
    let follow = match a.follow {
        Some(s) if !(s.is_finite() && s > 0.0) => {
            bail!("--follow must be a positive number of seconds, not {s}")
        }
        f => f.map(Duration::from_secs_f64),
    };
    let rt = claimnav_runtime::transport::runtime(1)?;
    let mut lines = Vec::new();
    let (reply, last) = rt.block_on(claimnav_runtime::task_client::submit(
        &t,
        &a.client.fleet,
        &req,
        wait,
        follow,
        &mut |st| {
            let line = serde_json::to_string(st).unwrap_or_default();
            let _ = emit(&line);
            lines.push(line);
        },
    ))?;
    // The reply first when not following (it is all there is), last otherwise: a script
    // reads the id from the first line either way.
    if follow.is_none() {
        emit(&serde_json::to_string(&reply)?)?;
    }
    Ok(match (reply, last, follow) {
        (TaskReply::Rejected { message, .. }, _, _) => {
            eprintln!("rejected: {message}");
            ExitCode::from(1)
        }
        (_, Some(TaskStateWord::Done), _) | (_, _, None) => ExitCode::SUCCESS,
        (_, Some(TaskStateWord::Failed), _) => ExitCode::from(1),
        (_, state, Some(f)) => {
            eprintln!(
                "the task was not done within {:.0} s (last state: {state:?})",
                f.as_secs_f64()
            );
            ExitCode::from(1)
        }
    })
}

fn list(a: TaskClientArgs) -> Result<ExitCode> {
    let (t, wait) = transport(&a)?;
    let rt = claimnav_runtime::transport::runtime(1)?;
    let tasks = rt.block_on(claimnav_runtime::task_client::list(&t, &a.fleet, wait))?;
    emit(&serde_json::to_string_pretty(&tasks)?)?;
    Ok(ExitCode::SUCCESS)
}
