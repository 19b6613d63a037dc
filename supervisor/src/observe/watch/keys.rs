//! The view's keyboard: bytes read from the terminal and parsed into the few keys the view
//! knows, and the news that the terminal has gone away.
//!
//! Not crossterm's event reader: when the terminal goes away (its tmux session killed, an
//! ssh connection dropped) a read returns 0 bytes or `EIO`, and crossterm 0.29 retries that
//! read forever inside one `poll`/`read` call — a watcher that outlived its terminal spun
//! there at 60-90 % CPU, deaf to every signal. Here end of file, `EIO` and a hangup
//! (`POLLHUP`) all mean [`Input::Gone`], and every wait is bounded, so the caller checks its
//! quit flags between two waits.

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use nix::poll::{poll, PollFd, PollFlags, PollTimeout};
use std::fs::File;
use std::io::{IsTerminal, Read};
use std::os::fd::AsFd;
use std::time::Duration;

/// What one wait on the keyboard brought.
#[derive(Debug, PartialEq, Eq)]
pub enum Input {
    /// The keys pressed (none when the wait timed out or a signal cut it short).
    Keys(Vec<KeyEvent>),
    /// The terminal is gone: end of file, a read error or a hangup.
    Gone,
}

/// The terminal's input side.
pub struct Keyboard {
    tty: File,
}

impl Keyboard {
    /// The terminal: standard input if it is one, else the controlling terminal
    /// (`/dev/tty`), as crossterm picks it.
    pub fn open() -> std::io::Result<Self> {
        let stdin = std::io::stdin();
        let tty = if stdin.is_terminal() {
            File::from(stdin.as_fd().try_clone_to_owned()?)
        } else {
            File::options().read(true).open("/dev/tty")?
        };
        Ok(Self { tty })
    }

    /// Waits up to `timeout` for keys.
    pub fn wait(&mut self, timeout: Duration) -> Input {
        let ms = u16::try_from(timeout.as_millis()).unwrap_or(u16::MAX);
        let mut fds = [PollFd::new(self.tty.as_fd(), PollFlags::POLLIN)];
        match poll(&mut fds, PollTimeout::from(ms)) {
            Ok(0) | Err(nix::errno::Errno::EINTR) => return Input::Keys(vec![]),
            Ok(_) => {}
            Err(_) => return Input::Gone,
        }
        let revents = fds[0].revents().unwrap_or(PollFlags::empty());
        if revents.intersects(PollFlags::POLLHUP | PollFlags::POLLERR | PollFlags::POLLNVAL) {
            return Input::Gone;
        }
        if !revents.contains(PollFlags::POLLIN) {
            return Input::Keys(vec![]);
        }
        let mut buf = [0u8; 256];
        match self.tty.read(&mut buf) {
            // In raw mode a live terminal never reads 0 bytes: Ctrl-D is a byte.
            Ok(0) => Input::Gone,
            Ok(n) => Input::Keys(parse(&buf[..n])),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => Input::Keys(vec![]),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Input::Keys(vec![]),
            Err(_) => Input::Gone,
        }
    }

    /// Whether the terminal has hung up (a wait of zero that consumes no key).
    pub fn hung_up(&self) -> bool {
        let mut fds = [PollFd::new(self.tty.as_fd(), PollFlags::empty())];
        match poll(&mut fds, PollTimeout::ZERO) {
            Ok(_) => fds[0].revents().is_some_and(|r| {
                r.intersects(PollFlags::POLLHUP | PollFlags::POLLERR | PollFlags::POLLNVAL)
            }),
            Err(nix::errno::Errno::EINTR) => false,
            Err(_) => true,
        }
    }
}

/// The keys in `bytes` as a terminal in raw mode sends them: printable characters,
/// Enter, Esc, Ctrl-C, and the `ESC [` / `ESC O` sequences of the arrows, Home, End,
/// PageUp and PageDown (both the `H`/`F` and the `1~`/`4~` forms). Other sequences are
/// skipped; an incomplete one at the end is dropped.
pub fn parse(bytes: &[u8]) -> Vec<KeyEvent> {
    let key = |code| KeyEvent::new(code, KeyModifiers::NONE);
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let b = bytes[i];
        match b {
            0x1b if matches!(bytes.get(i + 1), Some(b'[' | b'O')) => {
                let start = i + 2;
                let Some(len) = bytes[start..]
                    .iter()
                    .position(|c| (0x40..=0x7e).contains(c))
                else {
                    break;
                };
                let (params, fin) = (&bytes[start..start + len], bytes[start + len]);
                let number = std::str::from_utf8(params)
                    .ok()
                    .and_then(|p| p.split(';').next()?.parse::<u32>().ok());
                let code = match fin {
                    b'A' => Some(KeyCode::Up),
                    b'B' => Some(KeyCode::Down),
                    b'C' => Some(KeyCode::Right),
                    b'D' => Some(KeyCode::Left),
                    b'H' => Some(KeyCode::Home),
                    b'F' => Some(KeyCode::End),
                    b'~' => match number {
                        Some(1 | 7) => Some(KeyCode::Home),
                        Some(4 | 8) => Some(KeyCode::End),
                        Some(5) => Some(KeyCode::PageUp),
                        Some(6) => Some(KeyCode::PageDown),
                        _ => None,
                    },
                    _ => None,
                };
                out.extend(code.map(key));
                i = start + len + 1;
            }
            0x1b => {
                out.push(key(KeyCode::Esc));
                i += 1;
            }
            0x03 => {
                out.push(KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL));
                i += 1;
            }
            b'\r' | b'\n' => {
                out.push(key(KeyCode::Enter));
                i += 1;
            }
            0x20..=0x7e => {
                out.push(key(KeyCode::Char(char::from(b))));
                i += 1;
            }
            _ => {
                // Another control byte, or a multi-byte character: not a key of the view.
                let width = match b {
                    0xc0..=0xdf => 2,
                    0xe0..=0xef => 3,
                    0xf0..=0xf7 => 4,
                    _ => 1,
                };
                i += width;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn codes(bytes: &[u8]) -> Vec<KeyCode> {
        parse(bytes).into_iter().map(|k| k.code).collect()
    }

    #[test]
    fn raw_terminal_bytes_parse_into_the_views_keys() {
        assert_eq!(
            codes(b" q+-<>"),
            [' ', 'q', '+', '-', '<', '>'].map(KeyCode::Char)
        );
        assert_eq!(
            codes(b"\x1b[C\x1b[D\x1bOC\x1b[H\x1b[F\x1b[1~\x1b[4~\x1b[5~\x1b[6~"),
            [
                KeyCode::Right,
                KeyCode::Left,
                KeyCode::Right,
                KeyCode::Home,
                KeyCode::End,
                KeyCode::Home,
                KeyCode::End,
                KeyCode::PageUp,
                KeyCode::PageDown
            ]
        );
        assert_eq!(codes(b"\x1b"), [KeyCode::Esc]);
        assert_eq!(codes(b"\x1b[1;5C"), [KeyCode::Right]);
        assert_eq!(
            codes(b"\x1b[2~x"),
            [KeyCode::Char('x')],
            "unknown sequence skipped"
        );
        assert_eq!(
            codes(b"a\x1b[1"),
            [KeyCode::Char('a')],
            "cut sequence dropped"
        );
        assert_eq!(codes("é q".as_bytes()), [' ', 'q'].map(KeyCode::Char));
        let ctrl_c = parse(b"\x03");
        assert_eq!(ctrl_c[0].code, KeyCode::Char('c'));
        assert!(ctrl_c[0].modifiers.contains(KeyModifiers::CONTROL));
    }
}
