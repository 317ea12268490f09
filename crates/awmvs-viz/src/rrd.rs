//! The `.rrd` file: rerun's encoder over a temporary file, fed by a sink of our own so that a
//! write error reaches the caller (rerun's own file sink would only log it).

use crate::VizError;
use rerun::external::re_build_info::CrateVersion;
use rerun::external::re_log_encoding::{Encoder, EncodingOptions};
use rerun::log::LogMsg;
use rerun::sink::{LogSink, SinkFlushError};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

/// The `.rrd` being written: an encoder over a temporary file next to the target, renamed over
/// it only when complete, so a failed run never leaves a truncated recording under its name.
pub(crate) struct RrdWriter {
    target: PathBuf,
    tmp: PathBuf,
    pub(crate) shared: Arc<Mutex<SinkState>>,
    /// Cleared once the temporary file has been renamed.
    armed: bool,
}

/// What the sink and the writer share: the encoder, and the first write error.
pub(crate) struct SinkState {
    encoder: Option<Encoder<BufWriter<File>>>,
    error: Option<String>,
}

impl RrdWriter {
    pub(crate) fn create(target: &Path) -> Result<Self, VizError> {
        let name = target.file_name().ok_or_else(|| {
            VizError::Input(format!(
                "--rrd {}: expected a file path (e.g. out.rrd)",
                target.display()
            ))
        })?;
        let dir = match target.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&dir)
            .map_err(|e| VizError::file(format!("creating {}", dir.display()), e))?;
        let mut tmp_name = std::ffi::OsString::from(".");
        tmp_name.push(name);
        tmp_name.push(format!(".{}.tmp", std::process::id()));
        let tmp = dir.join(tmp_name);
        let file = File::create(&tmp)
            .map_err(|e| VizError::file(format!("creating {}", tmp.display()), e))?;
        let writer = Self {
            target: target.to_path_buf(),
            tmp,
            shared: Arc::new(Mutex::new(SinkState {
                encoder: None,
                error: None,
            })),
            armed: true,
        };
        let encoder = Encoder::new_eager(
            CrateVersion::LOCAL,
            EncodingOptions::PROTOBUF_COMPRESSED,
            BufWriter::new(file),
        )
        .map_err(|source| VizError::Encode {
            context: format!("writing {}", writer.tmp.display()),
            source,
        })?;
        lock(&writer.shared).encoder = Some(encoder);
        Ok(writer)
    }

    /// Ends the stream (footer), syncs and renames; returns the file's size in bytes.
    pub(crate) fn finish(mut self) -> Result<u64, VizError> {
        let (encoder, error) = {
            let mut state = lock(&self.shared);
            (state.encoder.take(), state.error.take())
        };
        let context = || format!("writing {}", self.tmp.display());
        if let Some(e) = error {
            return Err(VizError::Write(format!("{}: {e}", context())));
        }
        let mut encoder = encoder
            .ok_or_else(|| VizError::Write(format!("{} was already closed", self.tmp.display())))?;
        let encode = |source| VizError::Encode {
            context: context(),
            source,
        };
        let io = |source| VizError::File {
            context: context(),
            source,
        };
        encoder.finish().map_err(encode)?;
        let file = encoder
            .into_inner()
            .map_err(encode)?
            .into_inner()
            .map_err(|e| io(e.into_error()))?;
        // On disk before it becomes visible under its name.
        file.sync_all().map_err(io)?;
        let bytes = file.metadata().map_err(io)?.len();
        drop(file);
        std::fs::rename(&self.tmp, &self.target).map_err(|e| {
            VizError::file(
                format!(
                    "renaming {} to {}",
                    self.tmp.display(),
                    self.target.display()
                ),
                e,
            )
        })?;
        self.armed = false;
        Ok(bytes)
    }
}

impl Drop for RrdWriter {
    fn drop(&mut self) {
        if self.armed {
            // The encoder (if still there) goes first, then its half-written file.
            lock(&self.shared).encoder = None;
            // Best effort: the error that got us here matters more.
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

fn lock(state: &Mutex<SinkState>) -> std::sync::MutexGuard<'_, SinkState> {
    // A panic while holding the lock cannot leave the encoder half-updated in a way that
    // matters more than the panic itself.
    state.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Feeds the recording stream's messages to the [`RrdWriter`]'s encoder, keeping the first
/// error for [`RrdWriter::finish`] (rerun's own file sink would only log it).
pub(crate) struct RrdSink(pub(crate) Arc<Mutex<SinkState>>);

impl LogSink for RrdSink {
    fn send(&self, msg: LogMsg) {
        let mut state = lock(&self.0);
        if state.error.is_some() {
            return;
        }
        let result = match state.encoder.as_mut() {
            Some(encoder) => encoder.append(&msg).map(|_| ()),
            None => return,
        };
        if let Err(e) = result {
            state.error = Some(e.to_string());
        }
    }

    fn flush_blocking(&self, _timeout: Duration) -> Result<(), SinkFlushError> {
        let mut state = lock(&self.0);
        if let Some(e) = &state.error {
            return Err(SinkFlushError::failed(e.clone()));
        }
        match state.encoder.as_mut() {
            Some(encoder) => encoder
                .flush_blocking()
                .map_err(|e| SinkFlushError::failed(e.to_string())),
            None => Ok(()),
        }
    }
}
