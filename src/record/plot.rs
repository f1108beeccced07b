//! The paper's Fig. 10 from a flight log: desired and actual x, y, z over time, the yaw
//! error and the servo angles, with the mission states as coloured bands.
//!
//! Reads the recorder's `flight.csv` (actual = the estimate) or a simulated flight's log
//! from `irland sim --log-dir` (actual = the truth), by column name.

use std::collections::HashMap;
use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("cannot read {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("{0}: not a flight log (needs the columns t_s, state and x/y/z)")]
    Format(String),
    #[error("{0} holds no rows")]
    Empty(String),
    #[error("output must end in .svg or .png: {0}")]
    OutputKind(String),
    #[error("no font for the labels: install Debian's fonts-dejavu-core ({0} not found)")]
    NoFont(&'static str),
    #[error("drawing failed: {0}")]
    Draw(String),
}

/// The log as columns.
pub struct FlightLog {
    pub t_s: Vec<f64>,
    pub state: Vec<String>,
    columns: HashMap<String, Vec<f64>>,
    /// Which columns hold the actual position.
    actual_prefix: &'static str,
}

impl FlightLog {
    /// Parses a log by column name through the `csv` crate (quoted fields such as an
    /// event text with commas are read whole); rows that do not parse (a torn last line)
    /// are skipped.
    pub fn parse(text: &str, path: &str) -> Result<FlightLog, PlotError> {
        let mut reader = csv::ReaderBuilder::new().flexible(true).from_reader(text.as_bytes());
        let header: Vec<String> = match reader.headers() {
            Ok(h) if !h.is_empty() => h.iter().map(str::to_string).collect(),
            _ => return Err(PlotError::Empty(path.into())),
        };
        let idx = |name: &str| header.iter().position(|h| h == name);
        let (Some(t_i), Some(s_i)) = (idx("t_s"), idx("state")) else { return Err(PlotError::Format(path.into())) };
        let actual_prefix = if idx("true_x_m").is_some() {
            "true_"
        } else if idx("x_m").is_some() {
            ""
        } else {
            return Err(PlotError::Format(path.into()));
        };
        let mut log = FlightLog { t_s: Vec::new(), state: Vec::new(), columns: HashMap::new(), actual_prefix };
        for record in reader.records() {
            let Ok(f) = record else { continue };
            if f.len() != header.len() {
                continue;
            }
            let Ok(t) = f[t_i].parse::<f64>() else { continue };
            log.t_s.push(t);
            log.state.push(f[s_i].to_string());
            for (i, h) in header.iter().enumerate() {
                if i != t_i && i != s_i {
                    log.columns.entry(h.clone()).or_default().push(f[i].parse().unwrap_or(f64::NAN));
                }
            }
        }
        if log.t_s.is_empty() {
            return Err(PlotError::Empty(path.into()));
        }
        Ok(log)
    }

    fn column(&self, name: &str) -> Option<&[f64]> {
        self.columns.get(name).map(Vec::as_slice)
    }

    fn actual(&self, axis: &str) -> Option<&[f64]> {
        self.column(&format!("{}{axis}_m", self.actual_prefix))
    }

    /// Consecutive runs of one state: (start, end, state).
    pub fn bands(&self) -> Vec<(f64, f64, String)> {
        let mut out: Vec<(f64, f64, String)> = Vec::new();
        for (t, s) in self.t_s.iter().zip(&self.state) {
            match out.last_mut() {
                Some(b) if &b.2 == s => b.1 = *t,
                _ => out.push((*t, *t, s.clone())),
            }
        }
        out
    }
}

fn state_colour(state: &str) -> RGBColor {
    match state {
        "start" => RGBColor(255, 230, 200),
        "departure" => RGBColor(255, 245, 200),
        "tracking" => RGBColor(220, 240, 220),
        "approach" => RGBColor(210, 230, 250),
        "landing" => RGBColor(235, 220, 245),
        "lost" => RGBColor(250, 200, 200),
        _ => RGBColor(240, 240, 240),
    }
}

const FONT_PATHS: [&str; 2] =
    ["/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf", "/usr/share/fonts/TTF/DejaVuSans.ttf"];

fn register_font() -> Result<(), PlotError> {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        FONT_PATHS.iter().find_map(|p| std::fs::read(p).ok()).is_some_and(|bytes| {
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok()
        })
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::NoFont(FONT_PATHS[0]))
    }
}

type Series<'a> = (&'a str, Vec<f64>, RGBColor);

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    log: &FlightLog,
    title: &str,
    series: &[Series],
) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError::Draw(e.to_string());
    let (t0, t1) = (log.t_s[0], *log.t_s.last().unwrap_or(&1.0));
    let values = series.iter().flat_map(|s| s.1.iter().copied()).filter(|v| v.is_finite());
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (-1.0, 1.0) };
    let pad = ((hi - lo) * 0.1).max(0.01);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 16))
        .margin(6)
        .x_label_area_size(28)
        .y_label_area_size(48)
        .build_cartesian_2d(t0..t1.max(t0 + 1e-3), (lo - pad)..(hi + pad))
        .map_err(|e| err(&e))?;
    chart.configure_mesh().x_desc("t [s]").light_line_style(WHITE).draw().map_err(|e| err(&e))?;
    for (a, b, s) in log.bands() {
        chart
            .draw_series(std::iter::once(Rectangle::new([(a, lo - pad), (b, hi + pad)], state_colour(&s).filled())))
            .map_err(|e| err(&e))?;
    }
    for (name, ys, colour) in series {
        let pts = log.t_s.iter().zip(ys).filter(|(_, y)| y.is_finite()).map(|(t, y)| (*t, *y));
        chart
            .draw_series(LineSeries::new(pts, colour.stroke_width(1)))
            .map_err(|e| err(&e))?
            .label(*name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], *colour));
    }
    chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(|e| err(&e))?;
    Ok(())
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, log: &FlightLog) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError::Draw(e.to_string());
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let panels = root.split_evenly((5, 1));
    let get = |name: &str| log.column(name).map(<[f64]>::to_vec).unwrap_or_default();
    for (i, axis) in ["x", "y", "z"].iter().enumerate() {
        let actual = log.actual(axis).map(<[f64]>::to_vec).unwrap_or_default();
        let desired = log.column(&format!("set_{axis}_m")).map(<[f64]>::to_vec).unwrap_or_default();
        panel(&panels[i], log, &format!("{axis} [m]"), &[("desired", desired, RED), ("actual", actual, BLUE)])?;
    }
    // Yaw error: yaw minus the bearing of the pattern (the nose should point at it).
    let yaw = log.column(if log.actual_prefix.is_empty() { "yaw_rad" } else { "true_yaw_rad" }).unwrap_or(&[]);
    let (x, y) = (log.actual("x").unwrap_or(&[]), log.actual("y").unwrap_or(&[]));
    let yaw_err: Vec<f64> = yaw
        .iter()
        .zip(x.iter().zip(y))
        .map(|(w, (x, y))| crate::estimate::geometry::wrap_angle(w - y.atan2(*x)).to_degrees())
        .collect();
    panel(&panels[3], log, "yaw error [°]", &[("yaw − bearing", yaw_err, BLUE)])?;
    let deg = |v: Vec<f64>| v.into_iter().map(f64::to_degrees).collect::<Vec<_>>();
    panel(&panels[4], log, "servos [°]", &[("pan", deg(get("pan_rad")), RED), ("tilt", deg(get("tilt_rad")), BLUE)])?;
    root.present().map_err(|e| err(&e))
}

/// Draws `log` into an SVG or PNG file.
pub fn plot(log_path: &Path, output: &Path) -> Result<(), PlotError> {
    let p = log_path.display().to_string();
    let text = std::fs::read_to_string(log_path).map_err(|source| PlotError::Read { path: p.clone(), source })?;
    let log = FlightLog::parse(&text, &p)?;
    register_font()?;
    let size = (1000, 1200);
    match output.extension().and_then(|e| e.to_str()) {
        Some("svg") => draw(SVGBackend::new(output, size).into_drawing_area(), &log),
        Some("png") => draw(BitMapBackend::new(output, size).into_drawing_area(), &log),
        _ => Err(PlotError::OutputKind(output.display().to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_logs_skips_torn_rows_and_finds_state_bands() {
        let text = "t_s,state,x_m,y_m,z_m,yaw_rad,set_x_m\n0.0,start,1,0,0,0,\n0.1,start,1,0,0,0,1\n0.2,tracking,1,0,0,0,1\n0.3,track";
        let log = FlightLog::parse(text, "f.csv").unwrap();
        assert_eq!(log.t_s.len(), 3);
        assert_eq!(log.bands(), vec![(0.0, 0.1, "start".to_string()), (0.2, 0.2, "tracking".to_string())]);
        assert!(log.column("set_x_m").unwrap()[0].is_nan());
        assert!(matches!(FlightLog::parse("a,b\n1,2\n", "g.csv"), Err(PlotError::Format(_))));
        // An event with a comma, quoted by the recorder, stays one field.
        let text = "t_s,state,x_m,event\n0.0,start,1,\"param A = 1, was 2\"\n0.1,start,2,\n";
        let log = FlightLog::parse(text, "f.csv").unwrap();
        assert_eq!(log.column("x_m").unwrap(), [1.0, 2.0]);
    }
}
