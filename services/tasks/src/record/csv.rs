//! `trajectory.csv` written off the simulation's thread: the recorder hands over each row's
//! numbers in batches and a writer thread turns them into text ([`super::shortest`], the bytes
//! of `{:?}`) and writes them. The simulation waits only when the writer is a few batches
//! behind.

use ipc_types::{Diagnostics, RobotState};
use std::io::{self, Write};
use std::sync::mpsc::{self, Receiver, SyncSender};
use std::thread::JoinHandle;

/// The header of `trajectory.csv`.
pub const CSV_HEADER: &str = "tick,t,robot,x,y,theta,omega_r,omega_l,ref_x,ref_y,e_x,e_y,\
eta_ref_r,eta_ref_l,tau_r,tau_l,offset_x,offset_y,tau_es_r,tau_es_l";

/// Values of a row after `tick,t,robot`.
const VALUES: usize = 17;

/// One row: the tick, which robot (an index into the writer's names) and its values.
#[derive(Debug, Clone, Copy)]
struct Row {
    tick: u64,
    robot: u32,
    values: [f64; VALUES],
}

/// Rows handed over at once.
const BATCH: usize = 2048;
/// Batches that may wait for the writer before the simulation does.
const QUEUED: usize = 4;

/// The writer's end of `trajectory.csv`.
pub struct CsvWriter {
    batch: Vec<Row>,
    full: Option<SyncSender<Vec<Row>>>,
    empty: Receiver<Vec<Row>>,
    thread: Option<JoinHandle<io::Result<()>>>,
}

impl CsvWriter {
    /// Writes the header to `out` and starts the thread that writes the rows; `names[i]` is
    /// the robot column of robot index i, `dt` gives the `t` column (t = tick · dt).
    pub fn spawn(mut out: Box<dyn Write + Send>, names: Vec<String>, dt: f64) -> io::Result<Self> {
        writeln!(out, "{CSV_HEADER}")?;
        let (full, rows) = mpsc::sync_channel::<Vec<Row>>(QUEUED);
        let (give_back, empty) = mpsc::sync_channel::<Vec<Row>>(QUEUED + 1);
        let thread = std::thread::Builder::new()
            .name("trajectory.csv".into())
            .spawn(move || {
                let mut line = Vec::with_capacity(512);
                for mut batch in rows {
                    for row in &batch {
                        format_row(&mut line, row, &names, dt);
                        out.write_all(&line)?;
                    }
                    batch.clear();
                    // the simulation makes a new batch if this one is not back in time
                    let _ = give_back.try_send(batch);
                }
                out.flush()
            })?;
        Ok(Self {
            batch: Vec::with_capacity(BATCH),
            full: Some(full),
            empty,
            thread: Some(thread),
        })
    }

    /// Adds the row of robot `robot` (an index into the names) at `tick`.
    pub fn row(
        &mut self,
        tick: u64,
        robot: u32,
        s: &RobotState,
        tau: (f64, f64),
        d: &Diagnostics,
    ) -> io::Result<()> {
        self.batch.push(Row {
            tick,
            robot,
            values: [
                s.x,
                s.y,
                s.theta,
                s.omega_r,
                s.omega_l,
                d.ref_x,
                d.ref_y,
                d.e_x,
                d.e_y,
                d.eta_ref_r,
                d.eta_ref_l,
                tau.0,
                tau.1,
                d.offset_x,
                d.offset_y,
                d.tau_es_r,
                d.tau_es_l,
            ],
        });
        if self.batch.len() >= BATCH {
            self.hand_over()?;
        }
        Ok(())
    }

    fn hand_over(&mut self) -> io::Result<()> {
        let next = self
            .empty
            .try_recv()
            .unwrap_or_else(|_| Vec::with_capacity(BATCH));
        let batch = std::mem::replace(&mut self.batch, next);
        let sent = self.full.as_ref().map(|tx| tx.send(batch));
        if let Some(Err(_)) = sent {
            // the writer stopped: its error says why
            self.join()?;
            return Err(io::Error::other("the trajectory.csv writer stopped early"));
        }
        Ok(())
    }

    /// Lets the writer end, waits for it and returns its error, if any.
    fn join(&mut self) -> io::Result<()> {
        self.full = None;
        match self.thread.take().map(JoinHandle::join) {
            None => Ok(()),
            Some(Ok(done)) => done,
            Some(Err(_)) => Err(io::Error::other("the trajectory.csv writer panicked")),
        }
    }

    /// Writes what is left and waits until every row is written and flushed.
    pub fn finish(&mut self) -> io::Result<()> {
        if !self.batch.is_empty() {
            self.hand_over()?;
        }
        self.join()
    }
}

impl Drop for CsvWriter {
    fn drop(&mut self) {
        // an abandoned run: let the thread end without waiting for it
        self.full = None;
    }
}

/// `tick,t,robot,values…\n`, every value as `{:?}` prints it.
fn format_row(line: &mut Vec<u8>, row: &Row, names: &[String], dt: f64) {
    line.clear();
    let _ = write!(line, "{},", row.tick);
    super::shortest::push_f64(line, row.tick as f64 * dt);
    line.push(b',');
    line.extend_from_slice(
        names
            .get(row.robot as usize)
            .map_or("?", String::as_str)
            .as_bytes(),
    );
    for v in row.values {
        line.push(b',');
        super::shortest::push_f64(line, v);
    }
    line.push(b'\n');
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// A writer whose bytes the test can read, failing after `limit` bytes.
    #[derive(Clone)]
    struct Shared(Arc<Mutex<Vec<u8>>>, usize);
    impl Write for Shared {
        fn write(&mut self, b: &[u8]) -> io::Result<usize> {
            let mut v = self.0.lock().map_err(|_| io::Error::other("poisoned"))?;
            if v.len() + b.len() > self.1 {
                return Err(io::Error::other("disk full"));
            }
            v.extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    fn state(x: f64) -> RobotState {
        RobotState {
            header: ipc_types::Header::new(1, 0),
            robot: ipc_types::RobotId::leader(),
            x,
            y: -x / 3.0,
            theta: 1e-7 * x,
            omega_r: 0.0,
            omega_l: 0.0,
        }
    }

    #[test]
    fn rows_are_written_in_order_as_debug_prints_them() {
        let buf = Shared(Arc::default(), usize::MAX);
        let mut w = CsvWriter::spawn(Box::new(buf.clone()), vec!["RL".into(), "RF1".into()], 0.01)
            .unwrap_or_else(|e| panic!("{e}"));
        let d = Diagnostics::default();
        let n = 3 * BATCH as u64 + 7;
        for k in 0..n {
            let s = state(k as f64 * 0.37);
            w.row(k, (k % 2) as u32, &s, (1.5, -2.0), &d)
                .unwrap_or_else(|e| panic!("{e}"));
        }
        w.finish().unwrap_or_else(|e| panic!("{e}"));
        let text = String::from_utf8(buf.0.lock().map(|v| v.clone()).unwrap_or_default())
            .unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len() as u64, n + 1);
        assert_eq!(lines[0], CSV_HEADER);
        for (k, line) in lines[1..].iter().enumerate() {
            let s = state(k as f64 * 0.37);
            let t = k as f64 * 0.01;
            let name = if k % 2 == 0 { "RL" } else { "RF1" };
            let expect = format!(
                "{k},{t:?},{name},{:?},{:?},{:?},0.0,0.0,0.0,0.0,0.0,0.0,0.0,0.0,1.5,-2.0,0.0,0.0,0.0,0.0",
                s.x, s.y, s.theta
            );
            assert_eq!(*line, expect);
        }
    }

    #[test]
    fn a_write_error_reaches_the_recorder() {
        let buf = Shared(Arc::default(), 10_000);
        let mut w = CsvWriter::spawn(Box::new(buf), vec!["RL".into()], 0.01)
            .unwrap_or_else(|e| panic!("{e}"));
        let d = Diagnostics::default();
        let mut failed = None;
        for k in 0..(20 * BATCH as u64) {
            if let Err(e) = w.row(k, 0, &state(1.0), (0.0, 0.0), &d) {
                failed = Some(e);
                break;
            }
        }
        let e = failed.map_or_else(|| w.finish().err(), Some);
        assert!(e.is_some_and(|e| e.to_string().contains("disk full")));
    }
}
