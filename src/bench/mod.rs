//! Bench procedures with the propellers off: the person at the bench is an [`Operator`]
//! that the procedure tells what to do and asks what happened. A terminal, a file of
//! answers, or (in tests) a simulated person acting on the emulated vehicle all fit.

pub mod axes;

use tokio::io::{AsyncBufRead, AsyncBufReadExt, Lines};

/// What the procedure asks; a simulated operator acts on it, a person reads the text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Prompt {
    /// Put the vehicle level and keep it still.
    Level,
    /// Tilt the vehicle right side down.
    RollRightDown,
    /// Lift the nose.
    NoseUp,
    /// Turn the vehicle counter-clockwise seen from above.
    TurnLeft,
    /// Which way the camera looks after a pan step (`left`/`right`, optionally the angle).
    PanDirection,
    /// Which way the camera looks after a tilt step (`up`/`down`, optionally the angle).
    TiltDirection,
    /// Confirm that the propellers are off.
    PropsOff,
    /// Which pair of motors spins clockwise seen from above.
    ClockwisePair,
    /// Which motor sped up during a pitch step.
    PitchResponse,
    /// Which motor sped up during a roll step.
    RollResponse,
    /// Which pair sped up during a yaw step.
    YawResponse,
}

/// Why a bench procedure stopped.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error("no answer (end of input): the procedure was stopped")]
    Aborted,
    #[error("{0}")]
    Failed(String),
    #[error("reading the answer: {0}")]
    Io(#[from] std::io::Error),
}

/// The person at the bench.
#[allow(async_fn_in_trait)] // used as a generic, never as `dyn`
pub trait Operator {
    /// Tells the operator something.
    fn say(&mut self, text: &str);
    /// Asks and waits for the answer line (trimmed); `live` gives the current readings,
    /// for an operator that shows them while it waits.
    async fn ask(
        &mut self,
        prompt: Prompt,
        text: &str,
        live: &(dyn Fn() -> String + Sync),
    ) -> Result<String, BenchError>;
}

/// An operator on text lines: the terminal (live readings redrawn in place while waiting)
/// or a file of answers, one per line (each echoed with the readings at that moment).
pub struct LineOperator<R> {
    lines: Lines<R>,
    interactive: bool,
}

impl<R: AsyncBufRead + Unpin> LineOperator<R> {
    /// Answers from `input`; `interactive` redraws the live readings while waiting.
    pub fn new(input: R, interactive: bool) -> Self {
        LineOperator { lines: input.lines(), interactive }
    }
}

impl<R: AsyncBufRead + Unpin> Operator for LineOperator<R> {
    fn say(&mut self, text: &str) {
        println!("{text}");
    }

    async fn ask(
        &mut self,
        _prompt: Prompt,
        text: &str,
        live: &(dyn Fn() -> String + Sync),
    ) -> Result<String, BenchError> {
        println!("{text}");
        let mut redraw = tokio::time::interval(std::time::Duration::from_millis(250));
        let line = loop {
            tokio::select! {
                line = self.lines.next_line() => break line?,
                _ = redraw.tick(), if self.interactive => {
                    use std::io::Write;
                    print!("\r  {}   ", live());
                    let _ = std::io::stdout().flush();
                }
            }
        };
        let answer = line.ok_or(BenchError::Aborted)?.trim().to_string();
        if !self.interactive {
            println!("> {answer}   ({})", live());
        }
        Ok(answer)
    }
}
