//! Operational-space control of the tool-centre point, after robosuite's OSC_POSE
//! (`controllers/osc.py`, v1.4): a PD law in task space, decoupled by the operational-space
//! inertia Λ for position and orientation, plus gravity/Coriolis compensation and a
//! null-space posture term:
//!
//!   τ = Jᵀ [Λp (Kp∘eₚ − Kd∘v); Λo (Kp∘eₒ − Kd∘ω)] + b(q, q̇) + Nᵀ M (kₙ(q₀ − q) − 2√kₙ q̇)
//!
//! with eₒ = ½ Σₖ rₖ × r*ₖ, Kd = 2ζ√Kp, J̄ = M⁻¹ Jᵀ Λ, N = I − J̄ J. It is recomputed at every
//! physics substep against the goal the last action set.

use crate::raw;
use crate::world::Indices;
use dexdiff_core::scenario::ControllerSpec;
use mujoco_rs::mujoco_c::{mjData, mjModel};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

type M7 = SMatrix<f64, 7, 7>;
type M6 = SMatrix<f64, 6, 6>;
type J6 = SMatrix<f64, 6, 7>;
type V7 = SVector<f64, 7>;

#[derive(Debug, Clone)]
pub struct OscGains {
    pub kp_pos: f64,
    pub kp_ori: f64,
    pub kd_pos: f64,
    pub kd_ori: f64,
    pub kp_null: f64,
    pub kd_null: f64,
}

impl OscGains {
    pub fn from_spec(c: &ControllerSpec) -> Self {
        Self {
            kp_pos: c.kp_pos,
            kp_ori: c.kp_ori,
            kd_pos: 2.0 * c.damping_ratio * c.kp_pos.sqrt(),
            kd_ori: 2.0 * c.damping_ratio * c.kp_ori.sqrt(),
            kp_null: c.nullspace_kp,
            kd_null: 2.0 * c.nullspace_kp.sqrt(),
        }
    }
}

/// The controller with its scratch buffers (no allocation per substep).
pub struct Osc {
    pub gains: OscGains,
    /// Posture the null-space term pulls towards (the joint configuration at reset).
    pub q0: V7,
    pub goal_pos: Vector3<f64>,
    pub goal_rot: Matrix3<f64>,
    jacp: Vec<f64>,
    jacr: Vec<f64>,
    mfull: Vec<f64>,
}

/// What one torque computation saw, for tests and diagnostics.
#[derive(Debug, Clone, Copy)]
pub struct OscState {
    pub pos_error: f64,
    pub ori_error: f64,
    /// True when some joint torque hit its limit before clipping.
    pub saturated: bool,
}

impl Osc {
    pub fn new(gains: OscGains, nv: usize) -> Self {
        Self {
            gains,
            q0: V7::zeros(),
            goal_pos: Vector3::zeros(),
            goal_rot: Matrix3::identity(),
            jacp: vec![0.0; 3 * nv],
            jacr: vec![0.0; 3 * nv],
            mfull: vec![0.0; nv * nv],
        }
    }

    /// Joint torques for the current state (positions and velocities already computed,
    /// i.e. after `mj_step1` or `mj_forward`). Writes them to the arm actuators' ctrl.
    pub fn apply(&mut self, m: &mjModel, d: &mut mjData, idx: &Indices) -> OscState {
        let nv = m.nv as usize;
        let site = idx.tcp_site;
        // SAFETY: site_xpos/site_xmat hold nsite·3 / nsite·9 numbers; qpos/qvel/qfrc_bias nq/nv.
        let (x, r, qpos, qvel, bias) = unsafe {
            (
                raw::view(d.site_xpos, m.nsite as usize, 3),
                raw::view(d.site_xmat, m.nsite as usize, 9),
                raw::view(d.qpos, m.nq as usize, 1),
                raw::view(d.qvel, nv, 1),
                raw::view(d.qfrc_bias, nv, 1),
            )
        };
        let x = Vector3::new(x[3 * site], x[3 * site + 1], x[3 * site + 2]);
        let rot = Matrix3::from_row_slice(&r[9 * site..9 * site + 9]);
        raw::jac_site(m, d, site, &mut self.jacp, &mut self.jacr);
        raw::full_inertia(m, d, &mut self.mfull);

        let dof = idx.arm_dof;
        let mut j = J6::zeros();
        let mut mass = M7::zeros();
        let mut q = V7::zeros();
        let mut qd = V7::zeros();
        let mut b = V7::zeros();
        for c in 0..7 {
            for row in 0..3 {
                j[(row, c)] = self.jacp[row * nv + dof[c]];
                j[(row + 3, c)] = self.jacr[row * nv + dof[c]];
            }
            for c2 in 0..7 {
                mass[(c, c2)] = self.mfull[dof[c] * nv + dof[c2]];
            }
            q[c] = qpos[idx.arm_qpos[c]];
            qd[c] = qvel[dof[c]];
            b[c] = bias[dof[c]];
        }
        let twist = j * qd;
        let v = twist.fixed_rows::<3>(0).into_owned();
        let w = twist.fixed_rows::<3>(3).into_owned();

        let e_p = self.goal_pos - x;
        let e_o = orientation_error(&self.goal_rot, &rot);
        let g = &self.gains;
        let f = e_p * g.kp_pos - v * g.kd_pos;
        let t = e_o * g.kp_ori - w * g.kd_ori;

        let m_inv = mass.cholesky().map(|c| c.inverse()).unwrap_or_else(|| mass.pseudo_inverse(1e-12).unwrap());
        let jp = j.fixed_rows::<3>(0).into_owned();
        let jr = j.fixed_rows::<3>(3).into_owned();
        let lambda_full: M6 = spd_inverse6(&(j * m_inv * j.transpose()));
        let lambda_p = spd_inverse3(&(jp * m_inv * jp.transpose()));
        let lambda_o = spd_inverse3(&(jr * m_inv * jr.transpose()));

        let mut wrench = SVector::<f64, 6>::zeros();
        wrench.fixed_rows_mut::<3>(0).copy_from(&(lambda_p * f));
        wrench.fixed_rows_mut::<3>(3).copy_from(&(lambda_o * t));
        let mut tau = j.transpose() * wrench + b;

        // Null-space posture torques: do not disturb the task.
        let j_bar = m_inv * j.transpose() * lambda_full;
        let n = M7::identity() - j_bar * j;
        let posture = mass * ((self.q0 - q) * g.kp_null - qd * g.kd_null);
        tau += n.transpose() * posture;

        let mut saturated = false;
        // SAFETY: ctrl holds nu numbers; the arm actuator ids are < nu.
        let ctrl = unsafe { raw::view_mut(d.ctrl, m.nu as usize, 1) };
        for c in 0..7 {
            let lim = idx.torque_limits[c];
            if tau[c] < lim[0] || tau[c] > lim[1] {
                saturated = true;
            }
            ctrl[idx.arm_act[c]] = tau[c].clamp(lim[0], lim[1]);
        }
        OscState { pos_error: e_p.norm(), ori_error: e_o.norm(), saturated }
    }
}

/// robosuite's orientation error: ½ Σₖ (rₖ × r*ₖ), rₖ the columns of the current rotation.
pub fn orientation_error(desired: &Matrix3<f64>, current: &Matrix3<f64>) -> Vector3<f64> {
    let mut e = Vector3::zeros();
    for k in 0..3 {
        e += current.column(k).cross(&desired.column(k));
    }
    e * 0.5
}

fn spd_inverse6(a: &M6) -> M6 {
    a.cholesky().map(|c| c.inverse()).unwrap_or_else(|| a.pseudo_inverse(2.5e-4).unwrap())
}

fn spd_inverse3(a: &Matrix3<f64>) -> Matrix3<f64> {
    a.cholesky().map(|c| c.inverse()).unwrap_or_else(|| a.pseudo_inverse(2.5e-4).unwrap())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn orientation_error_is_the_rotation_vector_for_small_angles() {
        let cur = Matrix3::identity();
        let des = *Rotation3::from_scaled_axis(Vector3::new(0.01, -0.02, 0.005)).matrix();
        let e = orientation_error(&des, &cur);
        assert!((e - Vector3::new(0.01, -0.02, 0.005)).norm() < 1e-5, "{e}");
    }
}
