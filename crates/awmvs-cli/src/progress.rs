//! Progress bars: one style for every step that can take more than a second.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar over `len` items labelled `what`; hidden automatically when stderr is not a terminal.
pub fn bar(len: u64, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(len);
    let style = ProgressStyle::with_template(
        "{prefix:>12.bold} [{bar:30}] {pos}/{len} {msg} ({elapsed}, eta {eta})",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar())
    .progress_chars("=> ");
    pb.set_style(style);
    pb.set_prefix(what.to_string());
    pb
}

/// A spinner for a step whose length is not known in advance.
pub fn spinner(what: &str) -> ProgressBar {
    let pb = ProgressBar::new_spinner();
    let style = ProgressStyle::with_template("{prefix:>12.bold} {spinner} {msg} ({elapsed})")
        .unwrap_or_else(|_| ProgressStyle::default_spinner());
    pb.set_style(style);
    pb.set_prefix(what.to_string());
    pb.enable_steady_tick(std::time::Duration::from_millis(120));
    pb
}

/// Bars for the pipeline's [`awmvs_pipeline::Progress`]: a spinner for steps of unknown
/// length, a bar per prediction (depth slices for the network, views for the plane sweep;
/// with `-v`, each view's time and peak heap) and per fusion.
pub struct Bars {
    spinner: Option<ProgressBar>,
    predict: Option<ProgressBar>,
    fuse: ProgressBar,
    per_view: u64,
    start: u64,
    todo: usize,
}

impl Bars {
    pub fn new() -> Self {
        let fuse = bar(0, "fusing");
        fuse.finish_and_clear();
        Self {
            spinner: None,
            predict: None,
            fuse,
            per_view: 1,
            start: 0,
            todo: 0,
        }
    }

    /// Clears every bar.
    pub fn finish(&mut self) {
        if let Some(s) = self.spinner.take() {
            s.finish_and_clear();
        }
        if let Some(p) = &self.predict {
            p.finish_and_clear();
        }
        self.fuse.finish_and_clear();
    }
}

impl Default for Bars {
    fn default() -> Self {
        Self::new()
    }
}

impl awmvs_pipeline::Progress for Bars {
    fn working(&mut self, what: Option<&str>) {
        match what {
            Some(w) => self
                .spinner
                .get_or_insert_with(|| spinner("synth"))
                .set_message(w.to_string()),
            None => {
                if let Some(s) = self.spinner.take() {
                    s.finish_and_clear();
                }
            }
        }
    }

    fn predict(&mut self, event: awmvs_pipeline::PredictEvent) {
        use awmvs_pipeline::PredictEvent;
        if let PredictEvent::Planned { .. } = event {
            self.fuse.finish_and_clear();
            if let Some(p) = self.predict.take() {
                p.finish_and_clear();
            }
        }
        let pb = self.predict.get_or_insert_with(|| bar(0, "predict"));
        match event {
            PredictEvent::Planned {
                todo,
                steps_per_view,
                ..
            } => {
                self.todo = todo;
                self.per_view = steps_per_view as u64;
                pb.set_length(todo as u64 * self.per_view);
            }
            PredictEvent::ViewStarted { id, n } => {
                pb.set_message(format!("view {id} ({}/{})", n + 1, self.todo));
                self.start = n as u64 * self.per_view;
                pb.set_position(self.start);
                crate::HEAP.reset_peak();
            }
            PredictEvent::Step { done } => pb.set_position(self.start + done as u64),
            PredictEvent::ViewDone { id, seconds } => {
                pb.set_position(self.start + self.per_view);
                pb.suspend(|| {
                    tracing::debug!(
                        "view {id}: {seconds:.1} s, peak heap {:.0} MiB",
                        crate::HEAP.peak_bytes() as f64 / (1024.0 * 1024.0)
                    )
                });
            }
            PredictEvent::ViewSkipped { why, .. } => {
                pb.set_position(self.start + self.per_view);
                pb.suspend(|| tracing::warn!("skipping: {why}"));
            }
        }
    }

    fn fuse_started(&self, steps: usize) {
        if let Some(p) = &self.predict {
            p.finish_and_clear();
        }
        self.fuse.reset();
        self.fuse.set_length(steps as u64);
    }

    fn fuse_progress(&self, done: usize) {
        self.fuse.set_position(done as u64);
    }
}
