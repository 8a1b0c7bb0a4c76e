//! The pure core of `omni teleop`: terminal bytes -> keys, keys and time -> twists and actions,
//! and the status line. No I/O, no clock: the shell passes the time in seconds.
//!
//! A terminal sends no key-up, only the key and its auto-repeats, so a motion lasts
//! [`HOLD_S`] after the last key event: ticked at [`RATE_HZ`], the twist is zero at most
//! `HOLD_S + 1 / RATE_HZ` = 0.25 s after the last key, whatever was lost.

use omni_protocol::{BridgeStatus, LinkStatus, Twist2};

/// Twists per second while a key is held.
pub const RATE_HZ: f64 = 20.0;
/// How long one key event keeps a motion going, seconds: a keyboard repeats a held key every
/// 30-50 ms once it repeats at all.
pub const HOLD_S: f64 = 0.2;
/// Zero twists sent once a motion ends (more than one: a lost sample must not leave the robot
/// to the deadman). After them teleop falls silent, so a lower-priority source takes over.
pub const STOP_ZEROS: u32 = 3;
/// Each speed-up or slow-down key scales both speeds by this factor.
pub const SPEED_STEP: f64 = 1.1;
/// How long a note (an e-stop acknowledged, a release cancelled) stays on the status line, s.
pub const NOTE_S: f64 = 5.0;
/// The most of an e-stop reason the status line shows, characters.
const REASON_CHARS: usize = 40;

/// A key as the terminal sent it (in raw mode).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key {
    Char(char),
    Up,
    Down,
    Left,
    Right,
    /// Ctrl-C (raw mode delivers it as a byte, not as SIGINT).
    CtrlC,
    /// Anything else (function keys, other escape sequences, non-ASCII).
    Other,
}

/// Turns the bytes a raw-mode terminal sends into [`Key`]s, across reads (an arrow key's escape
/// sequence may be split between two reads).
#[derive(Debug, Default)]
pub struct KeyDecoder {
    /// Bytes of an escape sequence seen so far.
    pending: Vec<u8>,
}

impl KeyDecoder {
    pub fn feed(&mut self, bytes: &[u8]) -> Vec<Key> {
        let mut keys = Vec::new();
        for &b in bytes {
            if !self.pending.is_empty() {
                self.pending.push(b);
                match self.pending.as_slice() {
                    [0x1b, b'[' | b'O'] => {}
                    [0x1b, b'[' | b'O', last] if last.is_ascii_alphabetic() || *last == b'~' => {
                        keys.push(match last {
                            b'A' => Key::Up,
                            b'B' => Key::Down,
                            b'C' => Key::Right,
                            b'D' => Key::Left,
                            _ => Key::Other,
                        });
                        self.pending.clear();
                    }
                    [0x1b, b'[', .., last] if (0x40..=0x7e).contains(last) => {
                        keys.push(Key::Other);
                        self.pending.clear();
                    }
                    [0x1b, b'[', ..] if self.pending.len() < 16 => {}
                    [0x1b, other] => {
                        // ESC then a plain key (Alt+key): the key counts.
                        let other = *other;
                        self.pending.clear();
                        keys.push(Key::Other);
                        keys.extend(self.feed(&[other]));
                    }
                    _ => {
                        keys.push(Key::Other);
                        self.pending.clear();
                    }
                }
                continue;
            }
            keys.push(match b {
                0x1b => {
                    self.pending.push(b);
                    continue;
                }
                0x03 => Key::CtrlC,
                b if b.is_ascii_graphic() || b == b' ' => Key::Char(b as char),
                _ => Key::Other,
            });
        }
        keys
    }
}

/// What the shell must do for a key, besides publishing the twists [`Teleop::tick`] returns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Publish a zero twist now (space): do not wait for the next tick.
    StopNow,
    /// Engage the e-stop (acknowledged, like `omni estop`); the motion is already stopped.
    EStop,
    /// Release the e-stop (the person confirmed).
    Release,
    /// Send zeros and exit.
    Quit,
}

/// A motion direction: body-frame unit multipliers of (speed, speed, turn rate).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    pub name: &'static str,
    pub fx: f64,
    pub fy: f64,
    pub fw: f64,
}

const D: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// The motion of a key, if it is a motion key. Diagonals keep the speed (not sqrt 2 faster).
pub fn motion(key: Key) -> Option<Motion> {
    let m = |name, fx, fy, fw| Some(Motion { name, fx, fy, fw });
    match key {
        Key::Char('i') | Key::Up => m("forward", 1.0, 0.0, 0.0),
        Key::Char(',') | Key::Down => m("back", -1.0, 0.0, 0.0),
        Key::Char('j') | Key::Left => m("strafe left", 0.0, 1.0, 0.0),
        Key::Char('l') | Key::Right => m("strafe right", 0.0, -1.0, 0.0),
        Key::Char('u') => m("forward-left", D, D, 0.0),
        Key::Char('o') => m("forward-right", D, -D, 0.0),
        Key::Char('m') => m("back-left", -D, D, 0.0),
        Key::Char('.') => m("back-right", -D, -D, 0.0),
        Key::Char('a') => m("rotate left", 0.0, 0.0, 1.0),
        Key::Char('d') => m("rotate right", 0.0, 0.0, -1.0),
        _ => None,
    }
}

/// The key map, for the help text.
pub const HELP: &str = "\
keys (hold to move; the robot stops 0.25 s after the last key):
   u i o      forward-left  forward  forward-right      (or the arrow keys:
   j k l      strafe left   stop     strafe right        up/down forward/back,
   m , .      back-left     back     back-right          left/right strafe)
   a / d      rotate left / right
   + / -      faster / slower (both speeds, x1.1)
   space, k   stop            e  e-stop            r  release the e-stop (asks y/n)
   q, Ctrl-C  stop and quit";

/// Keyboard teleop's state: the speeds, the motion held and until when, the release prompt.
#[derive(Debug, Clone)]
pub struct Teleop {
    /// m/s, for translations.
    pub speed_m_s: f64,
    /// rad/s, for rotations.
    pub turn_rad_s: f64,
    max_speed_m_s: f64,
    max_turn_rad_s: f64,
    /// The motion and the time of its last key event, s.
    held: Option<(Motion, f64)>,
    zeros_left: u32,
    confirming_release: bool,
    /// The last thing worth telling the person and when, s (on the status line for [`NOTE_S`]).
    note: Option<(String, f64)>,
}

impl Teleop {
    /// Starts at `speed_m_s` / `turn_rad_s`, never faster than the maxima (the bridge refuses
    /// twists beyond its `safety` limits, which would stop the robot instead).
    pub fn new(speed_m_s: f64, turn_rad_s: f64, max_speed_m_s: f64, max_turn_rad_s: f64) -> Self {
        Teleop {
            speed_m_s: speed_m_s.min(max_speed_m_s),
            turn_rad_s: turn_rad_s.min(max_turn_rad_s),
            max_speed_m_s,
            max_turn_rad_s,
            held: None,
            zeros_left: 0,
            confirming_release: false,
            note: None,
        }
    }

    /// Shows `text` on the status line from `now_s` for [`NOTE_S`].
    pub fn note(&mut self, text: impl Into<String>, now_s: f64) {
        self.note = Some((text.into(), now_s));
    }

    /// Whether the release prompt (y/n) is up.
    pub fn confirming_release(&self) -> bool {
        self.confirming_release
    }

    /// The motion going on at `now_s`, if any.
    pub fn moving(&self, now_s: f64) -> Option<Motion> {
        self.held.filter(|(_, at)| now_s - at <= HOLD_S).map(|(m, _)| m)
    }

    /// Stops the motion: zeros follow on the next ticks.
    pub fn stop(&mut self) {
        if self.held.take().is_some() || self.zeros_left == 0 {
            self.zeros_left = STOP_ZEROS;
        }
    }

    pub fn on_key(&mut self, key: Key, now_s: f64) -> Option<Action> {
        if key == Key::CtrlC || key == Key::Char('q') {
            self.stop();
            return Some(Action::Quit);
        }
        if self.confirming_release {
            self.confirming_release = false;
            if matches!(key, Key::Char('y' | 'Y')) {
                self.note("releasing the e-stop...", now_s);
                return Some(Action::Release);
            }
            self.note("release cancelled", now_s);
            return None;
        }
        if let Some(m) = motion(key) {
            self.held = Some((m, now_s));
            return None;
        }
        match key {
            Key::Char(' ' | 'k') => {
                self.stop();
                Some(Action::StopNow)
            }
            Key::Char('e' | 'E') => {
                self.stop();
                self.note("engaging the e-stop...", now_s);
                Some(Action::EStop)
            }
            Key::Char('r' | 'R') => {
                self.stop();
                self.confirming_release = true;
                None
            }
            Key::Char('+' | '=') => {
                self.speed_m_s = (self.speed_m_s * SPEED_STEP).min(self.max_speed_m_s);
                self.turn_rad_s = (self.turn_rad_s * SPEED_STEP).min(self.max_turn_rad_s);
                None
            }
            Key::Char('-' | '_') => {
                self.speed_m_s /= SPEED_STEP;
                self.turn_rad_s /= SPEED_STEP;
                None
            }
            _ => None,
        }
    }

    /// What to publish on a tick at `now_s`: the held motion while it lasts, then
    /// [`STOP_ZEROS`] zeros, then nothing (`None`).
    pub fn tick(&mut self, now_s: f64) -> Option<Twist2> {
        if let Some(m) = self.moving(now_s) {
            return Some(Twist2::new(
                m.fx * self.speed_m_s,
                m.fy * self.speed_m_s,
                m.fw * self.turn_rad_s,
            ));
        }
        if self.held.take().is_some() {
            self.zeros_left = STOP_ZEROS;
        }
        if self.zeros_left > 0 {
            self.zeros_left -= 1;
            return Some(Twist2::ZERO);
        }
        None
    }
}

/// The status line, most important first (a narrow terminal cuts the end): the release
/// prompt or a recent note, then what the bridge (or simulator) said last on `state/bridge`
/// (`None`: nothing heard for a while), then the speeds and the motion.
pub fn status_line(t: &Teleop, now_s: f64, bridge: Option<&BridgeStatus>) -> String {
    let mut parts: Vec<String> = Vec::new();
    if t.confirming_release {
        parts.push("release the e-stop? y/n".into());
    } else if let Some((note, at)) = &t.note
        && now_s - at < NOTE_S
    {
        parts.push(note.clone());
    }
    match bridge {
        None => parts.push("no state/bridge heard (no bridge or simulator?)".into()),
        Some(s) => {
            parts.push(match &s.estop {
                Some(why) => {
                    let why: String = why.chars().take(REASON_CHARS).collect();
                    format!("E-STOP LATCHED ({why})")
                }
                None => "e-stop off".into(),
            });
            parts.push(match s.link {
                LinkStatus::Open => "link open".into(),
                LinkStatus::Simulated => "link simulated".into(),
                LinkStatus::Retrying | LinkStatus::Closed => {
                    let state = if s.link == LinkStatus::Closed { "CLOSED" } else { "RETRYING" };
                    let err = s.link_error.as_deref().unwrap_or("");
                    format!("link {state} {}", err.chars().take(REASON_CHARS).collect::<String>())
                }
            });
            parts.push(format!("source {}", s.source.as_deref().unwrap_or("none")));
        }
    }
    let moving = t.moving(now_s).map_or("stopped", |m| m.name);
    parts.push(format!("{:.2} m/s {:.2} rad/s {moving}", t.speed_m_s, t.turn_rad_s));
    parts.join(" | ")
}
