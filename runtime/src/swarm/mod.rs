//! The swarm as processes, seen from the orchestrator: the launcher brings a swarm up
//! ([`running::Swarm`], its [`processes`]), the supervisor keeps it (restarts, the fault plan of
//! [`faults`]) and the gathering turns the robots' records into the outputs (with the documents
//! of [`summary`]).

pub mod faults;
pub mod gather;
pub mod launcher;
pub mod processes;
pub mod running;
pub mod summary;
pub mod supervisor;
