//! Operator approval and dispatch. Nothing moves a robot without an approval record: the
//! planner proposes, the operator sees a preview of the policy executing the plan in
//! simulation, approves it (bound to the exact plan and preview they saw, and their name) or
//! rejects it, and only then is it dispatched; the start state is checked again right
//! before motion; a stop is always possible; every step goes to an append-only audit log.
//! No GUI code here: the Dispatch panel and `studio --headless dispatch` drive this.

pub mod audit;
pub mod flow;
pub mod robot;
pub mod ur;

pub use audit::{AuditEntry, AuditLog};
pub use flow::{DispatchFlow, FlowError, PlanRequest, Preview, Stage};
pub use robot::{ExecutionReport, RobotLink, SimRobot, StartState};
