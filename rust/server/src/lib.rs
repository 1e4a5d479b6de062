//! safemerge-server: the core's batch env behind dm_env_rpc v1, DeepMind's gRPC protocol for
//! environments (one bidirectional stream, `Environment.Process`). A world is a batch of N envs
//! created from the `gym.make` keywords plus `num_envs` and `seed` ([`world`]); a connection's
//! state and the server's worlds are in [`session`]; the messages in [`proto`].

pub mod bench;
pub mod error;
pub mod proto;
pub mod session;
pub mod tensor;
pub mod world;

use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Duration;

use tokio_stream::Stream;
use tonic::{Request, Response, Status, Streaming};

pub use session::{Registry, Session};
pub use world::{Limits, World};

/// The generated service (`build.rs`): `pb::environment_server` and `pb::environment_client`.
pub mod pb {
    include!(concat!(env!("OUT_DIR"), "/dm_env_rpc.v1.Environment.rs"));
}

/// Worlds at least this large step with the async worker handed off (`block_in_place`), so
/// that other connections keep being served meanwhile.
const BLOCKING_ENVS: usize = 64;

/// HTTP/2 flow-control window of a stream (bytes); connections get twice as much.
pub const WINDOW: u32 = 8 << 20;

/// The responses of one connection, computed as the client's requests arrive (no task of its
/// own: the stream is polled by the connection). Dropped when the client goes away, and with it
/// the session and the worlds it created.
pub struct Responses {
    inbound: Streaming<proto::EnvironmentRequest>,
    session: Session,
    done: bool,
}

impl Stream for Responses {
    type Item = Result<proto::EnvironmentResponse, Status>;

    fn poll_next(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<Option<Self::Item>> {
        if self.done {
            return Poll::Ready(None);
        }
        let this = &mut *self;
        match Pin::new(&mut this.inbound).poll_next(cx) {
            Poll::Pending => Poll::Pending,
            Poll::Ready(None) => {
                this.done = true;
                Poll::Ready(None)
            }
            // A message the transport refused (e.g. over the size limit): the stream ends with
            // its status.
            Poll::Ready(Some(Err(status))) => {
                this.done = true;
                Poll::Ready(Some(Err(status)))
            }
            Poll::Ready(Some(Ok(req))) => {
                let big = this.session.joined_envs() >= BLOCKING_ENVS;
                let resp = if big && multi_threaded() {
                    tokio::task::block_in_place(|| this.session.handle(req))
                } else {
                    this.session.handle(req)
                };
                Poll::Ready(Some(Ok(resp)))
            }
        }
    }
}

fn multi_threaded() -> bool {
    tokio::runtime::Handle::try_current()
        .is_ok_and(|h| h.runtime_flavor() == tokio::runtime::RuntimeFlavor::MultiThread)
}

/// The dm_env_rpc service over one registry of worlds.
pub struct EnvironmentService {
    pub registry: Arc<Registry>,
}

#[tonic::async_trait]
impl pb::environment_server::Environment for EnvironmentService {
    type ProcessStream = Responses;

    async fn process(
        &self,
        request: Request<Streaming<proto::EnvironmentRequest>>,
    ) -> Result<Response<Responses>, Status> {
        Ok(Response::new(Responses {
            inbound: request.into_inner(),
            session: Session::new(self.registry.clone()),
            done: false,
        }))
    }
}

/// Where to listen and how much to hold.
#[derive(Debug, Clone)]
pub struct Config {
    pub host: String,
    pub port: u16,
    pub limits: Limits,
    /// Stop on Ctrl-C and SIGTERM (the binary). The Python extension leaves signals to Python
    /// and stops through `stop` in [`run`].
    pub handle_signals: bool,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            host: "127.0.0.1".into(),
            port: 50051,
            limits: Limits::default(),
            handle_signals: true,
        }
    }
}

/// Serves `listener` until `shutdown` resolves.
pub async fn serve(
    listener: tokio::net::TcpListener,
    registry: Arc<Registry>,
    shutdown: impl std::future::Future<Output = ()>,
) -> Result<(), String> {
    let max = registry.limits.max_message_bytes;
    let svc = pb::environment_server::EnvironmentServer::new(EnvironmentService { registry })
        .max_decoding_message_size(max)
        .max_encoding_message_size(max);
    let incoming = tonic::transport::server::TcpIncoming::from(listener).with_nodelay(Some(true));
    // HTTP/2's default 64 KiB windows would cost a WINDOW_UPDATE round trip every 64 KiB of a
    // large world's step response.
    tonic::transport::Server::builder()
        .initial_stream_window_size(Some(WINDOW))
        .initial_connection_window_size(Some(2 * WINDOW))
        .add_service(svc)
        .serve_with_incoming_shutdown(incoming, shutdown)
        .await
        .map_err(|e| format!("the server failed: {e}"))
}

async fn signalled() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

/// Binds, reports the bound address to `on_bound` (port 0 picks a free one), and serves until
/// `stop()` says so (polled every 50 ms on the calling thread) or, with `handle_signals`, a
/// signal. Blocks the calling thread.
pub fn run(
    config: &Config,
    on_bound: impl FnOnce(SocketAddr),
    mut stop: impl FnMut() -> bool,
) -> Result<(), String> {
    // One async worker: a round trip then never waits for the OS to wake a second thread
    // (41 µs against 51 µs with two, BENCHMARKS.md); big worlds step in rayon's pool and hand
    // the worker off meanwhile (`BLOCKING_ENVS`).
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("safemerge-server")
        .enable_all()
        .build()
        .map_err(|e| format!("cannot start the async runtime: {e}"))?;
    rt.block_on(async {
        let addr = format!("{}:{}", config.host, config.port);
        let listener = tokio::net::TcpListener::bind(&addr)
            .await
            .map_err(|e| format!("cannot listen on {addr}: {e}"))?;
        let bound = listener.local_addr().map_err(|e| e.to_string())?;
        on_bound(bound);
        let registry = Arc::new(Registry::new(config.limits));
        let polled = async {
            let mut tick = tokio::time::interval(Duration::from_millis(50));
            loop {
                tick.tick().await;
                if stop() {
                    return;
                }
            }
        };
        let signals = config.handle_signals;
        let (tx, mut rx) = tokio::sync::watch::channel(false);
        let serving = serve(listener, registry, async move {
            let _ = rx.wait_for(|stop| *stop).await;
        });
        tokio::pin!(serving);
        tokio::select! {
            r = &mut serving => return r,
            _ = polled => {}
            _ = async { if signals { signalled().await } else { std::future::pending().await } } => {}
        }
        // Stop accepting; streams in flight get a moment, then connections are cut.
        let _ = tx.send(true);
        let _ = tokio::time::timeout(Duration::from_millis(500), serving).await;
        Ok(())
    })?;
    // Connections still open are dropped with the runtime (their worlds with them).
    rt.shutdown_timeout(Duration::from_secs(1));
    Ok(())
}
