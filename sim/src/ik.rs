//! Damped least-squares inverse kinematics for the start pose of an episode.

use crate::osc::orientation_error;
use crate::raw;
use crate::world::Indices;
use mujoco_rs::mujoco_c::{mjData, mjModel, mj_comPos, mj_kinematics};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

pub struct IkResult {
    pub q: [f64; 7],
    pub pos_error: f64,
    pub ori_error: f64,
}

/// Solves for arm joints that put the TCP at (`pos`, `rot`), starting from `seed`, within the
/// joint ranges. Leaves `d.qpos` at the solution (other joints untouched).
pub fn solve(m: &mjModel, d: &mut mjData, idx: &Indices, pos: &Vector3<f64>, rot: &Matrix3<f64>, seed: &[f64; 7]) -> IkResult {
    let nv = m.nv as usize;
    let (mut jacp, mut jacr) = (vec![0.0; 3 * nv], vec![0.0; 3 * nv]);
    // SAFETY: jnt_range holds njnt·2 numbers; dof_jntid nv.
    let (ranges, dof_jnt) = unsafe { (raw::view(m.jnt_range, m.njnt as usize, 2), raw::view(m.dof_jntid, nv, 1)) };
    let limits: Vec<[f64; 2]> = idx
        .arm_dof
        .iter()
        .map(|&dof| {
            let j = dof_jnt[dof] as usize;
            [ranges[2 * j], ranges[2 * j + 1]]
        })
        .collect();
    let mut q = SVector::<f64, 7>::from_column_slice(seed);
    let mut best = (f64::INFINITY, q, 0.0, 0.0);
    for _ in 0..300 {
        {
            let qpos = unsafe { raw::view_mut(d.qpos, m.nq as usize, 1) };
            for c in 0..7 {
                qpos[idx.arm_qpos[c]] = q[c];
            }
        }
        // SAFETY: valid model/data pair.
        unsafe {
            mj_kinematics(m, d);
            mj_comPos(m, d);
        }
        let (xs, rs) = unsafe { (raw::view(d.site_xpos, m.nsite as usize, 3), raw::view(d.site_xmat, m.nsite as usize, 9)) };
        let s = idx.tcp_site;
        let x = Vector3::new(xs[3 * s], xs[3 * s + 1], xs[3 * s + 2]);
        let r = Matrix3::from_row_slice(&rs[9 * s..9 * s + 9]);
        let ep = pos - x;
        let eo = orientation_error(rot, &r);
        let cost = ep.norm() + 0.1 * eo.norm();
        if cost < best.0 {
            best = (cost, q, ep.norm(), eo.norm());
        }
        if ep.norm() < 1e-5 && eo.norm() < 1e-4 {
            break;
        }
        raw::jac_site(m, d, s, &mut jacp, &mut jacr);
        let mut j = SMatrix::<f64, 6, 7>::zeros();
        for c in 0..7 {
            for row in 0..3 {
                j[(row, c)] = jacp[row * nv + idx.arm_dof[c]];
                j[(row + 3, c)] = jacr[row * nv + idx.arm_dof[c]];
            }
        }
        let mut e = SVector::<f64, 6>::zeros();
        e.fixed_rows_mut::<3>(0).copy_from(&ep);
        e.fixed_rows_mut::<3>(3).copy_from(&eo);
        let lambda2 = 1e-3;
        let jjt = j * j.transpose() + SMatrix::<f64, 6, 6>::identity() * lambda2;
        let dq = j.transpose() * jjt.cholesky().map(|c| c.solve(&e)).unwrap_or_else(SVector::zeros);
        let step = dq.norm();
        let scale = if step > 0.2 { 0.2 / step } else { 1.0 };
        q += dq * scale;
        for c in 0..7 {
            q[c] = q[c].clamp(limits[c][0] + 1e-3, limits[c][1] - 1e-3);
        }
    }
    let (_, qb, pe, oe) = best;
    let qpos = unsafe { raw::view_mut(d.qpos, m.nq as usize, 1) };
    for c in 0..7 {
        qpos[idx.arm_qpos[c]] = qb[c];
    }
    IkResult { q: std::array::from_fn(|i| qb[i]), pos_error: pe, ori_error: oe }
}
