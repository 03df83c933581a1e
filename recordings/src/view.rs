//! The live Foxglove view: a WebSocket server on 127.0.0.1 streaming the
//! annotated camera image, the estimate, and the command with its gains.
//!
//! One time base: a run's times (seconds from its first frame) are put on
//! the Unix clock by one offset, the run's start as Unix time, and that
//! same time is the image's header stamp, every message's log time and the
//! JSON messages' `t`.
//!
//! The foxglove crate (0.30.3, the newest release) never sets TCP_NODELAY
//! on its sockets and has no option for it, so a small JSON message sent
//! right after a JPEG waits for the JPEG's ACK (Nagle's algorithm). The
//! view sets it itself ([`crate::nodelay`]): on the listening socket, which
//! Linux copies to each socket it accepts, and again on every connection
//! when a client connects.

use std::sync::Arc;
use std::time::SystemTime;

use foxglove::websocket::ServerListener;
use foxglove::{ChannelBuilder, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};

use crate::error::{RecordingError, Result};
use crate::image_msg::jpeg_message;
use crate::messages::{seconds_to_ns, Command, Estimate, JsonMessage, JsonTopic, IMAGE_TOPIC};
use crate::nodelay;

/// The server and its channels.
pub struct LiveView {
    server: Option<WebSocketServerHandle>,
    image: foxglove::Channel<foxglove::messages::CompressedImage>,
    estimate: Arc<RawChannel>,
    command: Arc<RawChannel>,
    /// Unix time of the run's t = 0, s.
    epoch_s: f64,
}

fn json_channel(t: &JsonTopic) -> Result<Arc<RawChannel>> {
    ChannelBuilder::new(t.topic)
        .message_encoding("json")
        .schema(Schema::new(t.schema_name, "jsonschema", t.schema().into_bytes()))
        .build_raw()
        .map_err(|error| RecordingError::View { what: format!("cannot create the {} channel", t.topic), error })
}

/// Sets TCP_NODELAY on the server's sockets whenever a client connects.
struct NoDelay {
    port: std::sync::OnceLock<u16>,
}

impl ServerListener for NoDelay {
    fn on_client_connect(&self) {
        if let Some(port) = self.port.get() {
            nodelay::set_on_port(*port);
        }
    }
}

impl LiveView {
    /// Starts the server on 127.0.0.1:`port` (0 = any free port). `run_start`
    /// is the wall-clock time of the run's t = 0.
    pub fn start(port: u16, run_start: SystemTime) -> Result<Self> {
        let listener = Arc::new(NoDelay { port: std::sync::OnceLock::new() });
        let server = WebSocketServer::new()
            .name("pendulum live")
            .bind("127.0.0.1", port)
            .listener(listener.clone())
            .start_blocking()
            .map_err(|error| RecordingError::View { what: "cannot start it".into(), error })?;
        let _ = listener.port.set(server.port());
        nodelay::set_on_port(server.port());
        let epoch_s = run_start.duration_since(SystemTime::UNIX_EPOCH).map_or(0.0, |d| d.as_secs_f64());
        Ok(Self {
            server: Some(server),
            image: foxglove::Channel::new(IMAGE_TOPIC),
            estimate: json_channel(&Estimate::TOPIC)?,
            command: json_channel(&Command::TOPIC)?,
            epoch_s,
        })
    }

    /// The port it listens on.
    pub fn port(&self) -> u16 {
        self.server.as_ref().map_or(0, |s| s.port())
    }

    /// Unix time of the run's t = 0, s.
    pub fn epoch_s(&self) -> f64 {
        self.epoch_s
    }

    /// Publishes one frame's image (JPEG) at its time `frame_t_s`, and the
    /// estimate and command at theirs (all in seconds of the run).
    pub fn publish(&self, frame_t_s: f64, jpeg: Vec<u8>, estimate: &Estimate, command: &Command) {
        let t_ns = seconds_to_ns(self.epoch_s + frame_t_s);
        self.image.log_with_meta(&jpeg_message(t_ns, jpeg), PartialMetadata::with_log_time(t_ns));
        let estimate = Estimate { t: self.epoch_s + estimate.t, ..*estimate };
        if let Ok(b) = serde_json::to_vec(&estimate) {
            self.estimate.log_with_meta(&b, PartialMetadata::with_log_time(seconds_to_ns(estimate.t)));
        }
        let command = Command { t: self.epoch_s + command.t, ..command.clone() };
        if let Ok(b) = serde_json::to_vec(&command) {
            self.command.log_with_meta(&b, PartialMetadata::with_log_time(seconds_to_ns(command.t)));
        }
    }
}

impl Drop for LiveView {
    fn drop(&mut self) {
        if let Some(s) = self.server.take() {
            let _ = s.stop();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The server's socket for a client gets TCP_NODELAY from the moment it
    /// is accepted (before any WebSocket handshake), so no message of the
    /// view waits for an ACK behind a JPEG.
    #[test]
    fn accepted_connections_have_tcp_nodelay() {
        let view = LiveView::start(0, SystemTime::now()).unwrap();
        let port = view.port();
        assert_ne!(port, 0);
        let listening = nodelay::sockets_on_port(port);
        assert!(!listening.is_empty() && listening.iter().all(|fd| nodelay::is_set(*fd)), "the listening socket");
        let client = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
        // the server's runtime accepts it on its own thread: wait for its socket
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
        let accepted = loop {
            let now: Vec<_> = nodelay::sockets_on_port(port).into_iter().filter(|fd| !listening.contains(fd)).collect();
            if !now.is_empty() || std::time::Instant::now() > deadline {
                break now;
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        };
        assert!(!accepted.is_empty(), "the server never accepted the connection");
        for fd in accepted {
            assert!(nodelay::is_set(fd), "fd {fd} lacks TCP_NODELAY");
        }
        // the client's own socket is not the server's: left as it was
        use std::os::fd::AsRawFd;
        assert!(!nodelay::is_set(client.as_raw_fd()));
    }
}
