//! Thin, bounds-checked views of MuJoCo's raw arrays where mujoco-rs has no safe accessor
//! (or where the hot path must not allocate).

use mujoco_rs::mujoco_c::{mjData, mjModel, mjtNum};

/// `n·k` numbers starting at `ptr`, as a slice.
///
/// # Safety
/// `ptr` must point to at least `n * k` initialized values that outlive the slice.
pub unsafe fn view<'a, T>(ptr: *const T, n: usize, k: usize) -> &'a [T] {
    if ptr.is_null() || n * k == 0 {
        &[]
    } else {
        std::slice::from_raw_parts(ptr, n * k)
    }
}

/// # Safety
/// As [`view`], and nothing else may alias the data while the slice lives.
pub unsafe fn view_mut<'a, T>(ptr: *mut T, n: usize, k: usize) -> &'a mut [T] {
    if ptr.is_null() || n * k == 0 {
        &mut []
    } else {
        std::slice::from_raw_parts_mut(ptr, n * k)
    }
}

/// Position Jacobian and rotation Jacobian (each 3×nv, row-major) of a site.
pub fn jac_site(m: &mjModel, d: &mjData, site: usize, jacp: &mut [mjtNum], jacr: &mut [mjtNum]) {
    let nv = m.nv as usize;
    assert!(jacp.len() >= 3 * nv && jacr.len() >= 3 * nv && site < m.nsite as usize);
    // SAFETY: buffers are 3·nv long and the site id is in range (checked above).
    unsafe { mujoco_rs::mujoco_c::mj_jacSite(m, d, jacp.as_mut_ptr(), jacr.as_mut_ptr(), site as i32) }
}

/// The dense nv×nv joint-space inertia matrix, row-major.
pub fn full_inertia(m: &mjModel, d: &mjData, dst: &mut [mjtNum]) {
    let nv = m.nv as usize;
    assert!(dst.len() >= nv * nv);
    // SAFETY: dst holds nv·nv numbers. MuJoCo 3.17 signature: mj_fullM(m, d, dst).
    unsafe { mujoco_rs::mujoco_c::mj_fullM(m, d, dst.as_mut_ptr()) }
}
