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
                self.registry
                    .get(&r.world_name)?
                    .lock()
                    .reset(&r.settings)?;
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
            RpcError::new(
                Code::FailedPrecondition,
                "no world joined: send join_world first",
            )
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
        let name = format!(
            "world-{}",
            self.registry.next.fetch_add(1, Ordering::Relaxed)
        );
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
            let who = if mine {
                "this connection"
            } else {
                "a connection"
            };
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::{Settings, StepRequest};
    use crate::tensor;
    use crate::world::{ACTION, OBSERVATION, RESET, REWARD};

    fn registry(max_worlds: usize) -> Arc<Registry> {
        Arc::new(Registry::new(Limits {
            max_worlds,
            ..Limits::default()
        }))
    }

    fn send(s: &mut Session, r: Request) -> Result<Response, Status> {
        match s.handle(EnvironmentRequest { payload: Some(r) }).payload {
            Some(Response::Error(e)) => Err(e),
            Some(p) => Ok(p),
            None => panic!("a response without payload"),
        }
    }

    use crate::proto::Status;

    fn create(s: &mut Session, settings: Settings) -> Result<String, Status> {
        match send(
            s,
            Request::CreateWorld(proto::CreateWorldRequest { settings }),
        )? {
            Response::CreateWorld(c) => Ok(c.world_name),
            other => panic!("{other:?}"),
        }
    }

    fn join(s: &mut Session, name: &str) -> Result<proto::ActionObservationSpecs, Status> {
        match send(
            s,
            Request::JoinWorld(proto::JoinWorldRequest {
                world_name: name.into(),
                settings: Settings::new(),
            }),
        )? {
            Response::JoinWorld(j) => Ok(j.specs.unwrap()),
            other => panic!("{other:?}"),
        }
    }

    fn step(s: &mut Session, a: Option<Vec<f64>>, n: usize) -> Result<proto::StepResponse, Status> {
        let actions = a
            .map(|a| HashMap::from([(ACTION, tensor::doubles(&[n, 1], a))]))
            .unwrap_or_default();
        match send(
            s,
            Request::Step(StepRequest {
                actions,
                requested_observations: vec![OBSERVATION, REWARD, RESET],
            }),
        )? {
            Response::Step(r) => Ok(r),
            other => panic!("{other:?}"),
        }
    }

    fn setting(name: &str, t: proto::Tensor) -> Settings {
        Settings::from([(name.to_string(), t)])
    }

    #[test]
    fn no_settings_is_one_default_env_and_steps_match_the_core() {
        let reg = registry(4);
        let mut s = Session::new(reg.clone());
        let name = create(&mut s, Settings::new()).unwrap();
        let specs = join(&mut s, &name).unwrap();
        assert_eq!(specs.actions[&ACTION].shape, vec![1, 1]);
        // The reference: the core's batch env of SafeMerge-v0 (scenario "random"), seed 0.
        let (over, cfg) = safemerge_core::Keywords::default().configs().unwrap();
        let mut scn = safemerge_core::Scenario::named("random").unwrap();
        scn.override_filter(&over).unwrap();
        let mut reference =
            safemerge_core::BatchEnv::new(1, scn, cfg, 0, safemerge_core::Autoreset::NextStep)
                .unwrap();
        let mut buf = reference.buffers();
        reference.reset(Some(0), &mut buf.obs).unwrap();
        let first = step(&mut s, None, 1).unwrap();
        assert_eq!(
            first.observations[&OBSERVATION],
            tensor::floats(&[1, buf.obs.len()], buf.obs.clone())
        );
        assert_eq!(first.observations[&RESET], tensor::bools(&[1], vec![true]));
        for k in 0..50 {
            let a = vec![(k as f64 / 10.0).sin()];
            reference.step(&a, buf.out()).unwrap();
            let r = step(&mut s, Some(a), 1).unwrap();
            assert_eq!(
                r.observations[&OBSERVATION],
                tensor::floats(&[1, buf.obs.len()], buf.obs.clone())
            );
            assert_eq!(
                r.observations[&REWARD],
                tensor::doubles(&[1], buf.reward.clone())
            );
        }
    }

    #[test]
    fn bad_requests_get_errors_and_change_nothing() {
        let reg = registry(1);
        let mut s = Session::new(reg.clone());
        let e = create(&mut s, setting("fitler", tensor::int64s(&[], vec![1]))).unwrap_err();
        assert!(
            e.message.contains("unknown setting `fitler`"),
            "{}",
            e.message
        );
        let e = create(&mut s, setting("num_envs", tensor::int64s(&[], vec![0]))).unwrap_err();
        assert!(e.message.contains("`num_envs`: 0"), "{}", e.message);
        let e = create(
            &mut s,
            setting("alpha", tensor::doubles(&[], vec![f64::NAN])),
        )
        .unwrap_err();
        assert!(e.message.contains("`alpha`"), "{}", e.message);
        assert_eq!(reg.world_count(), 0);
        let e = join(&mut s, "nowhere").unwrap_err();
        assert_eq!(e.code, Code::NotFound as i32);
        let e = step(&mut s, None, 1).unwrap_err();
        assert!(e.message.contains("no world joined"), "{}", e.message);

        let name = create(&mut s, setting("num_envs", tensor::int64s(&[], vec![2]))).unwrap();
        let e = create(&mut s, Settings::new()).unwrap_err();
        assert_eq!(e.code, Code::ResourceExhausted as i32);
        join(&mut s, &name).unwrap();
        let first = step(&mut s, Some(vec![0.0; 5]), 2).unwrap(); // ignored: a sequence start
        let e = step(&mut s, Some(vec![0.0; 3]), 2).unwrap_err();
        assert!(e.message.contains("3 elements"), "{}", e.message);
        let e = step(&mut s, Some(vec![0.0, f64::INFINITY]), 2).unwrap_err();
        assert!(e.message.contains("`action[1, 0]` = inf"), "{}", e.message);
        // Nothing moved: the next good step is the first real one.
        let ok = step(&mut s, Some(vec![0.0, 0.0]), 2).unwrap();
        assert_ne!(
            ok.observations[&OBSERVATION],
            first.observations[&OBSERVATION]
        );
        let e = send(
            &mut s,
            Request::DestroyWorld(proto::DestroyWorldRequest {
                world_name: name.clone(),
            }),
        )
        .unwrap_err();
        assert!(e.message.contains("leave it first"), "{}", e.message);
    }

    #[test]
    fn a_closed_connection_frees_its_worlds_only() {
        let reg = registry(8);
        let mut a = Session::new(reg.clone());
        let mut b = Session::new(reg.clone());
        let wa = create(&mut a, Settings::new()).unwrap();
        let wb = create(&mut b, Settings::new()).unwrap();
        join(&mut a, &wa).unwrap();
        // One connection per world at a time.
        let e = join(&mut b, &wa).unwrap_err();
        assert!(
            e.message.contains("joined by another connection"),
            "{}",
            e.message
        );
        assert_eq!(reg.world_count(), 2);
        drop(a);
        assert_eq!(reg.world_count(), 1);
        join(&mut b, &wb).unwrap();
        step(&mut b, None, 1).unwrap();
        step(&mut b, Some(vec![0.5]), 1).unwrap();
        drop(b);
        assert_eq!(reg.world_count(), 0);
    }
}
