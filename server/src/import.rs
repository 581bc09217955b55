//! `spade.v1.Store/Import`: a scene graph file streamed in chunks, parsed as it arrives on a
//! blocking thread, mapped onto the 3DLSG and written by [`spade_interop::write`].
//!
//! The chunks go from the call's stream to the parser through a small channel, so the server
//! holds a few chunks of the file at a time, never the whole file; the parser reads them
//! through [`Chunks`], a [`Read`] over the channel's receiving end.

use std::io::Read;
use std::sync::Arc;

use spade_interop::{ImportError, spark_dsg};
use spade_proto::v1;
use tokio::sync::mpsc;
use tonic::Streaming;

use crate::error::RpcError;
use spade_proto::convert::map_warning_to_wire;

use crate::scene_graph::batch_warnings;
use crate::state::State;

/// The request message, for errors.
const MESSAGE: &str = "ImportChunk";
/// Chunks in flight between the stream and the parser.
const CHANNEL: usize = 8;
/// Records per batch: the CLI's default.
const BATCH_RECORDS: usize = 10_000;

/// The file's bytes, as the stream delivers them.
struct Chunks {
    receiver: mpsc::Receiver<Vec<u8>>,
    chunk: Vec<u8>,
    at: usize,
}

impl Read for Chunks {
    fn read(&mut self, buffer: &mut [u8]) -> std::io::Result<usize> {
        while self.at == self.chunk.len() {
            match self.receiver.blocking_recv() {
                Some(chunk) => {
                    self.chunk = chunk;
                    self.at = 0;
                }
                None => return Ok(0),
            }
        }
        let len = buffer.len().min(self.chunk.len() - self.at);
        buffer[..len].copy_from_slice(&self.chunk[self.at..self.at + len]);
        self.at += len;
        Ok(len)
    }
}

/// Runs one import: the first chunk names the format and session, the rest are data.
pub(crate) async fn import(
    state: Arc<State>,
    mut stream: Streaming<v1::ImportChunk>,
) -> Result<v1::ImportResponse, RpcError> {
    let first = stream
        .message()
        .await
        .map_err(RpcError::Stream)?
        .ok_or_else(|| {
            RpcError::invalid(
                MESSAGE,
                "format",
                "the stream is empty: send the file's chunks",
            )
        })?;
    if first.format != "spark-dsg" {
        return Err(RpcError::invalid(
            MESSAGE,
            "format",
            format!(
                "{:?} is not a format this server imports (spark-dsg)",
                first.format
            ),
        ));
    }
    let session = if first.session.is_empty() {
        String::from("import")
    } else {
        first.session
    };
    let limit = state.limits.max_import_bytes;
    let (sender, receiver) = mpsc::channel(CHANNEL);
    let worker = {
        let state = state.clone();
        let guard = state.write_guard();
        let span = tracing::Span::current();
        tokio::task::spawn_blocking(move || {
            span.in_scope(|| {
                let _guard = guard;
                let chunks = Chunks {
                    receiver,
                    chunk: Vec::new(),
                    at: 0,
                };
                let scene =
                    spark_dsg::read_json(chunks).and_then(|graph| spark_dsg::to_scene(&graph))?;
                let before = state.store.revision()?;
                let written = spade_interop::write(
                    &state.store,
                    &scene,
                    &session,
                    BATCH_RECORDS,
                    &mut |_, _| {},
                )?;
                if written.batches > 0 {
                    state.batch_changed_nodes();
                }
                let warnings = batch_warnings(&state, before, written.revisions[1]);
                Ok::<_, ImportError>((scene.report, written, warnings))
            })
        })
    };
    let mut received = first.data.len() as u64;
    let mut next = Some(first.data);
    while let Some(data) = next.take() {
        if received > limit {
            // Dropping the sender ends the file short: the parser fails, nothing is written.
            drop(sender);
            let _ = worker.await;
            return Err(RpcError::ImportTooLarge { received, limit });
        }
        if sender.send(data).await.is_err() {
            break; // the parser stopped: its error is the answer
        }
        match stream.message().await {
            Ok(Some(chunk)) => {
                received += chunk.data.len() as u64;
                next = Some(chunk.data);
            }
            Ok(None) => {}
            Err(status) => {
                drop(sender);
                let _ = worker.await;
                return Err(RpcError::Stream(status));
            }
        }
    }
    drop(sender);
    let (report, written, warnings) = worker.await?.map_err(RpcError::Import)?;
    tracing::info!(
        revisions = ?written.revisions,
        records = written.records,
        "import written"
    );
    let count = |value: usize| value as u64;
    Ok(v1::ImportResponse {
        first_revision: written.revisions[0],
        last_revision: written.revisions[1],
        batches: u32::try_from(written.batches).unwrap_or(u32::MAX),
        records: count(written.records),
        targets: count(report.targets),
        levels: count(report.levels),
        poses: count(report.poses),
        features: count(report.features),
        traversable_edges: count(report.traversable_edges),
        observational_edges: count(report.observational_edges),
        symbolic_edges: count(report.symbolic_edges),
        report_json: serde_json::to_string(&report).unwrap_or_default(),
        warnings: warnings.iter().map(map_warning_to_wire).collect(),
    })
}
