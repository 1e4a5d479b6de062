//! A Rust dm_env_rpc client that times step round trips against a server: what a client in a
//! compiled language pays per step (`safemerge bench --server` and BENCHMARKS.md use it).

use std::collections::HashMap;
use std::time::Instant;

use tokio_stream::wrappers::ReceiverStream;

use crate::pb::environment_client::EnvironmentClient;
use crate::proto::{self, EnvironmentRequest, Request, Response};
use crate::tensor;
use crate::world::ACTION;

/// Creates a world of `num_envs` envs on the server at `addr` (host:port), joins it, takes
/// `warmup` steps, then times `steps` steps one round trip at a time, requesting every
/// observation. Returns the mean seconds per step.
pub fn time_steps(addr: &str, num_envs: usize, warmup: usize, steps: usize) -> Result<f64, String> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?;
    rt.block_on(async {
        let channel = tonic::transport::Endpoint::from_shared(format!("http://{addr}"))
            .map_err(|e| format!("invalid address {addr:?}: {e}"))?
            .tcp_nodelay(true)
            .initial_stream_window_size(crate::WINDOW)
            .initial_connection_window_size(2 * crate::WINDOW)
            .connect()
            .await
            .map_err(|e| format!("cannot connect to {addr}: {e}"))?;
        let mut client = EnvironmentClient::new(channel)
            .max_decoding_message_size(usize::MAX)
            .max_encoding_message_size(usize::MAX);
        let (tx, rx) = tokio::sync::mpsc::channel::<EnvironmentRequest>(4);
        let mut inbound = client
            .process(ReceiverStream::new(rx))
            .await
            .map_err(|e| e.to_string())?
            .into_inner();
        let mut call = async |r: Request| -> Result<Response, String> {
            tx.send(EnvironmentRequest { payload: Some(r) })
                .await
                .map_err(|e| e.to_string())?;
            match inbound.message().await.map_err(|e| e.to_string())? {
                Some(proto::EnvironmentResponse {
                    payload: Some(Response::Error(s)),
                }) => Err(s.message),
                Some(proto::EnvironmentResponse { payload: Some(p) }) => Ok(p),
                _ => Err("the server closed the stream".into()),
            }
        };
        let settings = HashMap::from([(
            "num_envs".to_string(),
            tensor::int64s(&[], vec![num_envs as i64]),
        )]);
        let Response::CreateWorld(c) =
            call(Request::CreateWorld(proto::CreateWorldRequest { settings })).await?
        else {
            return Err("create_world: unexpected response".into());
        };
        let Response::JoinWorld(j) = call(Request::JoinWorld(proto::JoinWorldRequest {
            world_name: c.world_name.clone(),
            settings: HashMap::new(),
        }))
        .await?
        else {
            return Err("join_world: unexpected response".into());
        };
        let specs = j.specs.unwrap_or_default();
        let act_shape: Vec<usize> = specs.actions[&ACTION]
            .shape
            .iter()
            .map(|&d| d as usize)
            .collect();
        let size: usize = act_shape.iter().product();
        let mut requested: Vec<u64> = specs.observations.keys().copied().collect();
        requested.sort();
        let mut k = 0usize;
        let mut step = async || {
            k += 1;
            // A varying action in [-1, 1].
            let a: Vec<f64> = (0..size)
                .map(|i| (((k + i) % 21) as f64 - 10.0) / 10.0)
                .collect();
            let req = proto::StepRequest {
                actions: HashMap::from([(ACTION, tensor::doubles(&act_shape, a))]),
                requested_observations: requested.clone(),
            };
            call(Request::Step(req)).await.map(|_| ())
        };
        for _ in 0..warmup {
            step().await?;
        }
        let t0 = Instant::now();
        for _ in 0..steps {
            step().await?;
        }
        let per_step = t0.elapsed().as_secs_f64() / steps.max(1) as f64;
        call(Request::LeaveWorld(proto::LeaveWorldRequest {})).await?;
        call(Request::DestroyWorld(proto::DestroyWorldRequest {
            world_name: c.world_name,
        }))
        .await?;
        Ok(per_step)
    })
}
