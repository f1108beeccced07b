//! What the operator sees on the terminal: a line per state change or notice and a live status
//! line (plain lines once a second when stderr is not a terminal).

use std::io::{IsTerminal, Write};

use crate::stack::StackOutput;

pub struct Status {
    tty: bool,
    last_print_s: f64,
}

impl Default for Status {
    fn default() -> Self {
        Status { tty: std::io::stderr().is_terminal(), last_print_s: f64::NEG_INFINITY }
    }
}

impl Status {
    pub fn line(&self, text: &str) {
        let mut e = std::io::stderr().lock();
        if self.tty {
            let _ = write!(e, "\r\x1b[2K");
        }
        let _ = writeln!(e, "{text}");
    }

    pub fn update(&mut self, now_s: f64, out: &StackOutput, battery_v: Option<f64>, link_ok: bool) {
        if let Some(t) = &out.transition {
            self.line(&format!("[{:8.2} s] {} → {}: {}", now_s, t.from, t.to, t.reason));
        }
        if let Some(notice) = &out.notice {
            self.line(&format!("[{now_s:8.2} s] {notice}"));
        }
        let interval = if self.tty { 0.2 } else { 1.0 };
        if now_s - self.last_print_s < interval {
            return;
        }
        self.last_print_s = now_s;
        let pose = match &out.estimate {
            Ok(e) => format!(
                "x {:+.2} y {:+.2} z {:+.2} m  yaw {:+5.1}°  conf {:3.0}",
                e.position_m.x,
                e.position_m.y,
                e.position_m.z,
                e.yaw_rad.to_degrees(),
                e.confidence
            ),
            Err(e) => format!("no pose ({e})"),
        };
        let batt = battery_v.map_or("–".to_string(), |v| format!("{v:.1} V"));
        let text = format!(
            "{:8.2} s  {:<9} {}  batt {}  link {}",
            now_s,
            out.state.name(),
            pose,
            batt,
            if link_ok { "ok" } else { "LOST" }
        );
        let mut e = std::io::stderr().lock();
        if self.tty {
            let _ = write!(e, "\r\x1b[2K{text}");
            let _ = e.flush();
        } else {
            let _ = writeln!(e, "{text}");
        }
    }

    pub fn finish(&self) {
        if self.tty {
            let _ = writeln!(std::io::stderr());
        }
    }
}
