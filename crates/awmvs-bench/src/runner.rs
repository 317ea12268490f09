//! Running one case in a child process (`<exe> --quiet bench net-case ...`), and the probes of
//! each (kind, V, tape), each in processes of their own.

use crate::BenchError;
use crate::case::CaseOutput;
use crate::probe::{Probe, probe_plan};
use crate::report::Kind;
use awmvs_net::DeviceKind;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Runs the hidden `bench net-case` of the binary `exe` in a child process.
#[derive(Debug, Clone)]
pub struct Runner {
    /// The `awmvs` binary (the CLI passes `std::env::current_exe()`).
    pub exe: PathBuf,
    pub device: DeviceKind,
    /// `RAYON_NUM_THREADS` of the child; 0 leaves it unset.
    pub threads: usize,
}

/// A pipe read to its end on a thread of its own (so that a chatty child never blocks).
fn drain(pipe: Option<impl Read + Send + 'static>) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(mut p) = pipe {
            let _ = p.read_to_string(&mut s);
        }
        s
    })
}

impl Runner {
    /// `(kind, H, W, V)` at each of `depths`; `None` when it ran past `timeout` (it is killed).
    pub fn run(
        &self,
        case: (Kind, usize, usize, usize),
        depths: &[usize],
        reps: usize,
        checkpointing: bool,
        timeout: Duration,
    ) -> Result<Option<CaseOutput>, BenchError> {
        let (kind, height, width, views) = case;
        let ds: Vec<String> = depths.iter().map(usize::to_string).collect();
        let mut cmd = Command::new(&self.exe);
        cmd.args(["--quiet", "bench", "net-case", "--kind", kind.name()])
            .args([
                "--width",
                &width.to_string(),
                "--height",
                &height.to_string(),
            ])
            .args(["--views", &views.to_string(), "--depths", &ds.join(",")])
            .args(["--reps", &reps.to_string(), "--device", self.device.name()])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        if checkpointing {
            cmd.arg("--checkpointing");
        }
        if self.threads > 0 {
            cmd.env("RAYON_NUM_THREADS", self.threads.to_string());
        }
        let what = format!(
            "{kind} {width}x{height} V={views} D={}{}",
            ds.join(","),
            if checkpointing { " (ckpt)" } else { "" }
        );
        let mut child = cmd
            .spawn()
            .map_err(|e| BenchError::file("starting", &self.exe, e))?;
        let out = drain(child.stdout.take());
        let err = drain(child.stderr.take());
        let start = Instant::now();
        let status = loop {
            if let Some(status) = child.try_wait()? {
                break Some(status);
            }
            if start.elapsed() > timeout {
                child.kill().ok();
                child.wait().ok();
                break None;
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        let stdout = out.join().unwrap_or_default();
        let stderr = err.join().unwrap_or_default();
        let Some(status) = status else {
            return Ok(None);
        };
        if !status.success() {
            let tail: String = {
                let chars: Vec<char> = stderr.trim().chars().collect();
                chars[chars.len().saturating_sub(2000)..].iter().collect()
            };
            return Err(BenchError::Failed(format!(
                "{what}: the child failed ({status}):\n{tail}"
            )));
        }
        let line = stdout
            .lines()
            .last()
            .ok_or_else(|| BenchError::Failed(format!("{what}: the child printed nothing")))?;
        let parsed = serde_json::from_str(line).map_err(|source| BenchError::Parse {
            context: format!("{what}: unreadable child output {line:?}"),
            source,
        })?;
        Ok(Some(parsed))
    }
}

/// Probes (kind, V, tape) once and keeps the fit.
pub(crate) struct Prober<'a> {
    pub(crate) runner: &'a Runner,
    pub(crate) tiny: bool,
    /// Timed runs per probe (the fastest is kept).
    pub(crate) reps: usize,
    pub(crate) timeout: Duration,
    pub(crate) fits: BTreeMap<(Kind, usize, bool), Probe>,
}

impl Prober<'_> {
    pub(crate) fn get(
        &mut self,
        kind: Kind,
        views: usize,
        checkpointing: bool,
        say: &mut dyn FnMut(String),
    ) -> Result<&Probe, BenchError> {
        let key = (kind, views, checkpointing);
        if !self.fits.contains_key(&key) {
            let plan = probe_plan(kind, self.tiny);
            let mut outputs = Vec::new();
            for &(h, w) in &plan.sizes {
                let mut pair = Vec::new();
                for k in [plan.k1, plan.k2] {
                    say(format!(
                        "probing {kind} {w}x{h} V={views} D={k}{}",
                        if checkpointing { " ckpt" } else { "" }
                    ));
                    // One process per D, so that each peak RSS is that D's alone.
                    let out = self
                        .runner
                        .run(
                            (kind, h, w, views),
                            &[k],
                            self.reps,
                            checkpointing,
                            self.timeout,
                        )?
                        .ok_or_else(|| {
                            BenchError::Failed(format!(
                                "probe {kind} {w}x{h} V={views} D={k} ran past {:.0} s",
                                self.timeout.as_secs_f64()
                            ))
                        })?;
                    pair.push(out);
                }
                let b = pair.pop().ok_or(BenchError::Failed("probe pair".into()))?;
                let a = pair.pop().ok_or(BenchError::Failed("probe pair".into()))?;
                outputs.push((a, b));
            }
            let probe = Probe::fit(kind, &plan, &outputs)?;
            self.fits.insert(key, probe);
        }
        self.fits
            .get(&key)
            .ok_or(BenchError::Failed("probe cache".into()))
    }
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    /// Held by each test that writes and runs a script: a script written while another test
    /// thread forks could be inherited open for writing by that child, and running it would
    /// then fail with "text file busy" (ETXTBSY).
    static SCRIPTS: std::sync::Mutex<()> = std::sync::Mutex::new(());

    /// A stand-in for the binary: a shell script with `body`, its arguments in `args.txt`.
    fn fake_exe(dir: &std::path::Path, body: &str) -> PathBuf {
        let path = dir.join("fake-awmvs");
        let script = format!(
            "#!/bin/sh\necho \"$@\" > '{}'\n{body}\n",
            dir.join("args.txt").display()
        );
        std::fs::write(&path, script).unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
        path
    }

    fn runner(exe: PathBuf) -> Runner {
        Runner {
            exe,
            device: DeviceKind::Cpu,
            threads: 1,
        }
    }

    const LINE: &str = r#"{"base_mb":10.0,"runs":[{"d":3,"times":[0.5],"rss_mb":20.0}],"threads":1,"checkpointing":true}"#;

    #[test]
    fn the_child_gets_the_case_and_its_last_line_is_parsed() {
        let _one_at_a_time = SCRIPTS.lock().unwrap_or_else(|e| e.into_inner());
        let dir = tempfile::tempdir().unwrap();
        let exe = fake_exe(dir.path(), &format!("echo noise\necho '{LINE}'"));
        let out = runner(exe)
            .run(
                (Kind::Train, 32, 48, 2),
                &[3, 4],
                2,
                true,
                Duration::from_secs(30),
            )
            .unwrap()
            .unwrap();
        assert_eq!(out.base_mb, Some(10.0));
        assert_eq!(out.runs[0].times, vec![0.5]);
        assert_eq!(out.runs[0].heap_mb, None);
        let args = std::fs::read_to_string(dir.path().join("args.txt")).unwrap();
        assert_eq!(
            args.trim(),
            "--quiet bench net-case --kind train --width 48 --height 32 --views 2 \
             --depths 3,4 --reps 2 --device cpu --checkpointing"
        );
    }

    #[test]
    fn failures_name_the_case_and_a_slow_child_is_killed() {
        let _one_at_a_time = SCRIPTS.lock().unwrap_or_else(|e| e.into_inner());
        let dir = tempfile::tempdir().unwrap();
        let long = Duration::from_secs(30);
        let case = (Kind::Infer, 32, 32, 3);
        let e = runner(fake_exe(dir.path(), "echo broken >&2\nexit 3"))
            .run(case, &[2], 1, false, long)
            .unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with("infer 32x32 V=3 D=2: the child failed"),
            "{msg}"
        );
        assert!(msg.ends_with("broken"), "{msg}");
        let e = runner(fake_exe(dir.path(), "echo '{'"))
            .run(case, &[2], 1, false, long)
            .unwrap_err();
        assert!(e.to_string().contains("unreadable child output"), "{e}");
        let e = runner(fake_exe(dir.path(), "true"))
            .run(case, &[2], 1, false, long)
            .unwrap_err();
        assert!(e.to_string().contains("printed nothing"), "{e}");
        let slow = runner(fake_exe(dir.path(), "exec sleep 30"));
        let t = Instant::now();
        let out = slow
            .run(case, &[2], 1, false, Duration::from_millis(200))
            .unwrap();
        assert!(out.is_none());
        assert!(t.elapsed() < Duration::from_secs(20));
        let missing = runner(dir.path().join("absent"));
        let e = missing.run(case, &[2], 1, false, long).unwrap_err();
        assert!(e.to_string().starts_with("starting "), "{e}");
    }
}
