//! The live Foxglove view: a WebSocket server on 127.0.0.1 streaming the
//! annotated camera image, the estimate, and the command with its gains.

use std::sync::Arc;

use anyhow::{Context, Result};
use foxglove::{ChannelBuilder, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use pendulum_datasets::recording::{JsonTopic, COMMAND, ESTIMATE};

/// The server and its channels.
pub struct LiveView {
    server: Option<WebSocketServerHandle>,
    image: foxglove::Channel<foxglove::messages::CompressedImage>,
    estimate: Arc<RawChannel>,
    command: Arc<RawChannel>,
}

fn json_channel(t: &JsonTopic) -> Result<Arc<RawChannel>> {
    ChannelBuilder::new(t.topic)
        .message_encoding("json")
        .schema(Schema::new(t.schema_name, "jsonschema", t.schema.as_bytes().to_vec()))
        .build_raw()
        .with_context(|| format!("cannot create the {} channel", t.topic))
}

impl LiveView {
    /// Starts the server on 127.0.0.1:`port` (0 = any free port).
    pub fn start(port: u16) -> Result<Self> {
        let server = WebSocketServer::new().name("pendulum live").bind("127.0.0.1", port).start_blocking().context("cannot start the Foxglove WebSocket server")?;
        eprintln!("live view: open Foxglove and connect to ws://127.0.0.1:{}", server.port());
        Ok(Self {
            server: Some(server),
            image: foxglove::Channel::new("/camera/image"),
            estimate: json_channel(&ESTIMATE)?,
            command: json_channel(&COMMAND)?,
        })
    }

    /// Publishes one frame's image (JPEG), estimate and command.
    pub fn publish(&self, t_ns: u64, jpeg: Vec<u8>, estimate: &serde_json::Value, command: &serde_json::Value) {
        let ts = foxglove::messages::Timestamp::new((t_ns / 1_000_000_000) as u32, (t_ns % 1_000_000_000) as u32);
        self.image.log(&foxglove::messages::CompressedImage { timestamp: Some(ts), frame_id: "camera".into(), data: jpeg.into(), format: "jpeg".into() });
        if let Ok(b) = serde_json::to_vec(estimate) {
            self.estimate.log(&b);
        }
        if let Ok(b) = serde_json::to_vec(command) {
            self.command.log(&b);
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
