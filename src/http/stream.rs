//! Server-sent events: a job's progress as a REST stream, beside gRPC `WatchJob`.
//!
//! `GET /v1/jobs/{job_id}/events` answers `text/event-stream`: one `job` event (the same JSON
//! as `GET /v1/jobs/{job_id}`) at once and then on every change of status or progress, and
//! an `end` event after the terminal status. An unknown job is a 404 before the stream starts.
//! Keep-alive comments every 15 s keep proxies from closing an idle stream.

use super::error::HttpResult;
use super::extract::parse_id;
use super::views::JobView;
use crate::app::App;
use crate::store::JobStatus;
use axum::extract::{Path, State};
use axum::response::sse::{Event, KeepAlive, Sse};
use futures::Stream;
use std::convert::Infallible;
use std::time::Duration;
use tokio::sync::broadcast::error::RecvError;

/// Streams a job's progress (server-sent events).
#[utoipa::path(get, path = "/v1/jobs/{job_id}/events", tag = "prognosis", params(("job_id" = i64, Path, description = "Job id")),
    responses((status = 200, description = "text/event-stream: `job` events (JobView JSON) on every change, then `end`", content_type = "text/event-stream", body = String),
              (status = 404, description = "Unknown job", body = super::error::ErrorBody)))]
pub async fn job_events(
    State(app): State<App>,
    Path(id): Path<String>,
) -> HttpResult<Sse<impl Stream<Item = Result<Event, Infallible>>>> {
    let job_id = parse_id("job_id", &id)?;
    // Subscribe before the first read so no change between the two is missed.
    let events = app.job_events();
    let first = app.get_job(job_id).await?;
    let (tx, rx) = tokio::sync::mpsc::channel::<Event>(16);
    tokio::spawn(async move {
        let mut events = events;
        let shutdown = app.shutdown_signal();
        let mut last: Option<(JobStatus, u64)> = None;
        let mut job = first;
        loop {
            let key = (job.status, job.progress.to_bits());
            let terminal = job.status.is_terminal();
            if last != Some(key) {
                last = Some(key);
                let view = JobView::from(job);
                let data = serde_json::to_string(&view).unwrap_or_else(|_| "{}".into());
                if tx
                    .send(Event::default().event("job").data(data))
                    .await
                    .is_err()
                {
                    return; // the client went away
                }
            }
            if terminal {
                let _ = tx.send(Event::default().event("end").data("{}")).await;
                return;
            }
            // A change of this job, or a re-read every 500 ms regardless (a lagging channel
            // drops events; another process may run the job).
            let deadline = tokio::time::sleep(Duration::from_millis(500));
            tokio::pin!(deadline);
            loop {
                tokio::select! {
                    () = &mut deadline => break,
                    ev = events.recv() => match ev {
                        Ok(changed) if changed == job_id => break,
                        Ok(_) => {}
                        Err(RecvError::Lagged(_)) => break,
                        Err(RecvError::Closed) => return,
                    },
                    () = tx.closed() => return,
                    () = shutdown.cancelled() => {
                        let _ = tx.send(Event::default().event("error").data(
                            r#"{"error":{"kind":"busy","message":"the server is shutting down; watch again after it restarts","field":null}}"#,
                        )).await;
                        return;
                    }
                }
            }
            job = match app.get_job(job_id).await {
                Ok(j) => j,
                Err(e) => {
                    let body = serde_json::json!({"error": {"kind": e.kind().as_str(), "message": e.public_message(), "field": e.field()}});
                    let _ = tx
                        .send(Event::default().event("error").data(body.to_string()))
                        .await;
                    return;
                }
            };
        }
    });
    let stream =
        futures::stream::unfold(
            rx,
            |mut rx| async move { rx.recv().await.map(|e| (Ok(e), rx)) },
        );
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(15))))
}
