//! The live view: the recording's channels served over the Foxglove WebSocket protocol
//! while the run goes (`swarm run --live-view [ADDR]`), by the `foxglove` crate's server.
//! The writer thread hands each message to it as it writes it to run.mcap (the same bytes,
//! the same sim-time stamps), and broadcasts the sim time, so Foxglove's clock follows the
//! run. Built with the cargo feature `live-view`; without it [`LiveView::start`] says so.
//!
//! The crate's server listens on a loopback port of its own; the user's address is served
//! by the front door of `live_front`, which lets clients offer the protocol under its
//! published name `foxglove.websocket.v1` as well as under the crate's `foxglove.sdk.v1`.

use crate::RecordError;

/// A channel of the recording, as the live view advertises it.
#[derive(Debug, Clone)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub schema_name: String,
    pub schema: Vec<u8>,
}

/// The Foxglove WebSocket server of a run.
pub struct LiveView {
    #[cfg(feature = "live-view")]
    inner: imp::Server,
}

impl LiveView {
    /// Starts serving `channels` on `addr` (`host:port`; port 0: any free one).
    pub fn start(addr: &str, channels: &[ChannelInfo]) -> Result<Self, RecordError> {
        #[cfg(feature = "live-view")]
        {
            imp::Server::start(addr, channels).map(|inner| LiveView { inner })
        }
        #[cfg(not(feature = "live-view"))]
        {
            let _ = (addr, channels);
            Err(RecordError::NoLiveView)
        }
    }

    /// The address it listens on.
    pub fn addr(&self) -> String {
        #[cfg(feature = "live-view")]
        {
            self.inner.addr.clone()
        }
        #[cfg(not(feature = "live-view"))]
        {
            String::new()
        }
    }

    /// Sends one message of channel `id` (stamped `log_time`, ns of sim time).
    pub fn log(&self, id: u16, log_time: u64, data: &[u8]) {
        #[cfg(feature = "live-view")]
        self.inner.log(id, log_time, data);
        #[cfg(not(feature = "live-view"))]
        let _ = (id, log_time, data);
    }

    /// Tells the clients the sim time (ns).
    pub fn time(&self, t_ns: u64) {
        #[cfg(feature = "live-view")]
        self.inner.time(t_ns);
        #[cfg(not(feature = "live-view"))]
        let _ = t_ns;
    }
}

#[cfg(feature = "live-view")]
mod imp {
    use super::ChannelInfo;
    use crate::live_front::Front;
    use crate::RecordError;
    use foxglove::websocket::Capability;
    use foxglove::{
        ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle,
    };
    use std::collections::BTreeMap;
    use std::sync::Arc;

    pub struct Server {
        /// (dropped first: its clients are closed before the server stops)
        front: Option<Front>,
        handle: Option<WebSocketServerHandle>,
        /// (held: the server and the channels keep only a weak reference to it)
        _ctx: Arc<Context>,
        channels: BTreeMap<u16, Arc<RawChannel>>,
        pub addr: String,
    }

    fn bad(addr: &str, message: impl std::fmt::Display) -> RecordError {
        RecordError::LiveView {
            addr: addr.to_string(),
            message: message.to_string(),
        }
    }

    impl Server {
        pub fn start(addr: &str, channels: &[ChannelInfo]) -> Result<Self, RecordError> {
            let sock: std::net::SocketAddr = addr
                .parse()
                .map_err(|e| bad(addr, format!("not an address host:port ({e})")))?;
            let ctx = Context::new();
            let mut chans = BTreeMap::new();
            for c in channels {
                let ch = ChannelBuilder::new(c.topic.clone())
                    .message_encoding("json")
                    .schema(Schema::new(c.schema_name.clone(), "jsonschema", c.schema.clone()))
                    .context(&ctx)
                    .build_raw()
                    .map_err(|e| bad(addr, e))?;
                chans.insert(c.id, ch);
            }
            let handle = WebSocketServer::new()
                .name("swarm")
                .bind("127.0.0.1", 0)
                .capabilities([Capability::Time])
                .context(&ctx)
                .start_blocking()
                .map_err(|e| bad(addr, e))?;
            let upstream = std::net::SocketAddr::from(([127, 0, 0, 1], handle.port()));
            let front = match Front::start(sock, upstream) {
                Ok(f) => f,
                Err(e) => {
                    handle.stop().wait_blocking();
                    return Err(bad(addr, e));
                }
            };
            let addr = front.addr().to_string();
            Ok(Server {
                front: Some(front),
                handle: Some(handle),
                _ctx: ctx,
                channels: chans,
                addr,
            })
        }

        pub fn log(&self, id: u16, log_time: u64, data: &[u8]) {
            if let Some(c) = self.channels.get(&id) {
                c.log_with_meta(
                    data,
                    PartialMetadata {
                        log_time: Some(log_time),
                    },
                );
            }
        }

        pub fn time(&self, t_ns: u64) {
            if let Some(h) = &self.handle {
                h.broadcast_time(t_ns);
            }
        }
    }

    impl Drop for Server {
        fn drop(&mut self) {
            drop(self.front.take());
            if let Some(h) = self.handle.take() {
                h.stop().wait_blocking();
            }
        }
    }
}
