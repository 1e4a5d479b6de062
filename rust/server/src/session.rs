//! The server's worlds (shared by every connection) and one connection's session: which world
//! it joined and which it created. A connection that goes away frees the worlds it created.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use crate::error::{Code, RpcError};
use crate::proto::{self, EnvironmentRequest, EnvironmentResponse, Request, Response};
use crate::world::{Limits, World};

/// A world and whether a connection has joined it (one at a time).
pub struct Slot {
    world: Mutex<World>,
    joined: AtomicBool,
}

impl Slot {
    fn lock(&self) -> MutexGuard<'_, World> {
        // A panic while stepping would poison the lock; the world's state is still whole
        // (the core checks before it changes anything), so go on with it.
        self.world.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Every world of the server, by name.
pub struct Registry {
    worlds: Mutex<HashMap<String, Arc<Slot>>>,
    next: AtomicU64,
    pub limits: Limits,
}

impl Registry {
    pub fn new(limits: Limits) -> Self {
        Registry {
            worlds: Mutex::new(HashMap::new()),
            next: AtomicU64::new(0),
            limits,
        }
    }

    fn map(&self) -> MutexGuard<'_, HashMap<String, Arc<Slot>>> {
        self.worlds.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// How many worlds are alive.
    pub fn world_count(&self) -> usize {
        self.map().len()
    }

    fn get(&self, name: &str) -> Result<Arc<Slot>, RpcError> {
        self.map()
            .get(name)
            .cloned()
            .ok_or_else(|| RpcError::new(Code::NotFound, format!("no world named {name:?}")))
    }
}

/// One connection's state.
pub struct Session {
    registry: Arc<Registry>,
    joined: Option<(String, Arc<Slot>)>,
    created: Vec<String>,
}

fn ok(r: Response) -> EnvironmentResponse {
    EnvironmentResponse { payload: Some(r) }
}

impl Session {
    pub fn new(registry: Arc<Registry>) -> Self {
        Session {
            registry,
            joined: None,
            created: Vec::new(),
        }
    }

    /// Envs in the joined world (0 when none): big worlds step off the async workers.
    pub fn joined_envs(&self) -> usize {
        self.joined.as_ref().map_or(0, |(_, s)| s.lock().num_envs())
    }

    /// The response to one request: its own kind, or an error status naming the problem.
    pub fn handle(&mut self, req: EnvironmentRequest) -> EnvironmentResponse {
        match self.dispatch(req) {
            Ok(r) => ok(r),
            Err(e) => ok(Response::Error(e.status())),
        }
    }

    fn dispatch(&mut self, req: EnvironmentRequest) -> Result<Response, RpcError> {
        let req = req
            .payload
            .ok_or_else(|| RpcError::invalid("the request has no payload"))?;
        Ok(match req {
            Request::CreateWorld(r) => Response::CreateWorld(proto::CreateWorldResponse {
                world_name: self.create(&r.settings)?,
            }),
            Request::JoinWorld(r) => {
                if !r.settings.is_empty() {
                    let mut names: Vec<_> = r.settings.keys().collect();
                    names.sort();
                    return Err(RpcError::invalid(format!(
                        "join_world takes no settings (got {names:?}); settings go to create_world"
                    )));
                }
                Response::JoinWorld(proto::JoinWorldResponse {
                    specs: Some(self.join(&r.world_name)?),
                })
            }
            Request::Step(r) => Response::Step(self.joined()?.lock().step(&r)?),
            Request::Reset(r) => {
                let slot = self.joined()?;
                let mut w = slot.lock();
                w.reset(&r.settings)?;
                Response::Reset(proto::ResetResponse {
                    specs: Some(w.specs().clone()),
                })
            }
            Request::ResetWorld(r) => {
                self.registry.get(&r.world_name)?.lock().reset(&r.settings)?;
                Response::ResetWorld(proto::ResetWorldResponse {})
            }
            Request::LeaveWorld(_) => {
                self.leave();
                Response::LeaveWorld(proto::LeaveWorldResponse {})
            }
            Request::DestroyWorld(r) => {
                self.destroy(&r.world_name)?;
                Response::DestroyWorld(proto::DestroyWorldResponse {})
            }
            Request::Extension(a) => {
                return Err(RpcError::new(
                    Code::Unimplemented,
                    format!("no extensions are served (got {:?})", a.type_url),
                ))
            }
        })
    }

    fn joined(&self) -> Result<&Arc<Slot>, RpcError> {
        self.joined.as_ref().map(|(_, s)| s).ok_or_else(|| {
            RpcError::new(Code::FailedPrecondition, "no world joined: send join_world first")
        })
    }

    fn create(&mut self, settings: &proto::Settings) -> Result<String, RpcError> {
        let max = self.registry.limits.max_worlds;
        if self.registry.world_count() >= max {
            return Err(RpcError::new(
                Code::ResourceExhausted,
                format!("the server holds its limit of {max} worlds; destroy one first"),
            ));
        }
        // Built outside the registry's lock: a large world takes a while.
        let world = World::create(settings, &self.registry.limits)?;
        let name = format!("world-{}", self.registry.next.fetch_add(1, Ordering::Relaxed));
        let mut map = self.registry.map();
        if map.len() >= max {
            return Err(RpcError::new(
                Code::ResourceExhausted,
                format!("the server holds its limit of {max} worlds; destroy one first"),
            ));
        }
        map.insert(
            name.clone(),
            Arc::new(Slot {
                world: Mutex::new(world),
                joined: AtomicBool::new(false),
            }),
        );
        self.created.push(name.clone());
        Ok(name)
    }

    fn join(&mut self, name: &str) -> Result<proto::ActionObservationSpecs, RpcError> {
        if let Some((current, _)) = &self.joined {
            return Err(RpcError::new(
                Code::FailedPrecondition,
                format!("already joined to world {current:?}: leave it first"),
            ));
        }
        let slot = self.registry.get(name)?;
        if slot.joined.swap(true, Ordering::AcqRel) {
            return Err(RpcError::new(
                Code::FailedPrecondition,
                format!("world {name:?} is joined by another connection"),
            ));
        }
        let specs = {
            let mut w = slot.lock();
            w.restart_sequence();
            w.specs().clone()
        };
        self.joined = Some((name.to_string(), slot));
        Ok(specs)
    }

    fn leave(&mut self) {
        if let Some((_, slot)) = self.joined.take() {
            slot.joined.store(false, Ordering::Release);
        }
    }

    fn destroy(&mut self, name: &str) -> Result<(), RpcError> {
        let mut map = self.registry.map();
        let slot = map
            .get(name)
            .ok_or_else(|| RpcError::new(Code::NotFound, format!("no world named {name:?}")))?;
        let mine = self.joined.as_ref().is_some_and(|(n, _)| n == name);
        if slot.joined.load(Ordering::Acquire) {
            let who = if mine { "this connection" } else { "a connection" };
            return Err(RpcError::new(
                Code::FailedPrecondition,
                format!("world {name:?} is joined by {who}: leave it first"),
            ));
        }
        map.remove(name);
        self.created.retain(|n| n != name);
        Ok(())
    }
}

impl Drop for Session {
    /// The connection is gone: leave, and free every world it created.
    fn drop(&mut self) {
        self.leave();
        let mut map = self.registry.map();
        for name in self.created.drain(..) {
            map.remove(&name);
        }
    }
}
