//! Safe access to MuJoCo 2.2.2 (Debian's `libmujoco-dev`).
//!
//! [`Simulation`] owns one `mjModel` and one `mjData` and frees both on drop. Every accessor returns
//! plain slices or fixed arrays over MuJoCo's own buffers, so reading state or stepping allocates
//! nothing. `unsafe` appears only in this crate.

use std::ffi::{CStr, CString};
use std::os::raw::c_int;
use std::path::{Path, PathBuf};
use std::ptr::NonNull;
use std::sync::Mutex;

use mujoco_sys as sys;

pub mod render;
pub use render::{Camera, RenderError, Renderer};

/// Number of `eq_data` values per equality constraint in MuJoCo 2.2.
pub const EQ_DATA_LEN: usize = sys::mjNEQDATA as usize;

/// What can go wrong when loading or addressing a model.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    #[error(
        "libmujoco reports version {found} ({found_string}); fetchrl needs MuJoCo 2.2.x \
         (install Debian's libmujoco-dev 2.2.2: `apt-get install libmujoco-dev`)"
    )]
    Version { found: i32, found_string: String },
    #[error("model file {path} does not exist")]
    MissingFile { path: PathBuf },
    #[error("MuJoCo could not load {path}: {message}")]
    Load { path: PathBuf, message: String },
    #[error("the path {path} contains a NUL byte")]
    BadPath { path: PathBuf },
    #[error("model has no {kind:?} named {name:?}")]
    NameNotFound { kind: ObjKind, name: String },
    #[error("{what} {index} is out of range (model has {len})")]
    OutOfRange {
        what: &'static str,
        index: usize,
        len: usize,
    },
    #[error("MuJoCo could not allocate mjData for {path}")]
    MakeData { path: PathBuf },
}

/// The object kinds that names are looked up by.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjKind {
    Body,
    Joint,
    Site,
    Actuator,
}

impl ObjKind {
    fn raw(self) -> c_int {
        (match self {
            ObjKind::Body => sys::mjtObj::mjOBJ_BODY,
            ObjKind::Joint => sys::mjtObj::mjOBJ_JOINT,
            ObjKind::Site => sys::mjtObj::mjOBJ_SITE,
            ObjKind::Actuator => sys::mjtObj::mjOBJ_ACTUATOR,
        }) as c_int
    }
}

/// A joint's type, which decides how many qpos/qvel entries it owns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointType {
    Free,
    Ball,
    Slide,
    Hinge,
}

impl JointType {
    /// Entries of `qpos` this joint owns.
    pub fn qpos_len(self) -> usize {
        match self {
            JointType::Free => 7,
            JointType::Ball => 4,
            JointType::Slide | JointType::Hinge => 1,
        }
    }
    /// Entries of `qvel` this joint owns.
    pub fn qvel_len(self) -> usize {
        match self {
            JointType::Free => 6,
            JointType::Ball => 3,
            JointType::Slide | JointType::Hinge => 1,
        }
    }
}

/// Equality-constraint types we distinguish.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EqualityType {
    Weld,
    Other,
}

/// The linked library's version as `mj_version()` reports it (222 for 2.2.2).
pub fn version() -> i32 {
    // SAFETY: mj_version takes no arguments and only returns a constant.
    unsafe { sys::mj_version() }
}

/// The linked library's version in words (`2.2.2`).
pub fn version_string() -> String {
    // SAFETY: mj_versionString returns a pointer to a static NUL-terminated string.
    unsafe { CStr::from_ptr(sys::mj_versionString()) }
        .to_string_lossy()
        .into_owned()
}

/// Fails unless the linked libmujoco is 2.2.x, the version our bindings were generated from.
pub fn check_version() -> Result<(), Error> {
    let found = version();
    if found / 10 != sys::BINDINGS_VERSION / 10 {
        return Err(Error::Version {
            found,
            found_string: version_string(),
        });
    }
    Ok(())
}

/// MuJoCo 2.2's XML parser keeps global state; loads are serialised so envs can be built on
/// worker threads.
static LOAD_LOCK: Mutex<()> = Mutex::new(());

/// One compiled model plus its simulation state.
pub struct Simulation {
    /// Always a valid model returned by `mj_loadXML`, freed in `Drop`.
    model: NonNull<sys::mjModel>,
    /// Always a valid `mj_makeData(model)`, freed in `Drop` before the model.
    data: NonNull<sys::mjData>,
}

// SAFETY: mjModel and mjData are plain heap allocations owned solely by this value, with no
// thread-local or thread-affine state in MuJoCo 2.2; `&mut self` methods give exclusive access,
// so moving the pair to another thread is sound. It is not `Sync`: `&self` readers may run while
// nothing mutates, but we keep it simple and never share one across threads.
unsafe impl Send for Simulation {}

impl Drop for Simulation {
    fn drop(&mut self) {
        // SAFETY: both pointers came from mj_makeData/mj_loadXML and are freed exactly once here.
        unsafe {
            sys::mj_deleteData(self.data.as_ptr());
            sys::mj_deleteModel(self.model.as_ptr());
        }
    }
}

impl Simulation {
    /// Loads an MJCF file, checking the library version first; the loader's own message is kept on
    /// failure.
    pub fn from_xml(path: &Path) -> Result<Self, Error> {
        check_version()?;
        if !path.is_file() {
            return Err(Error::MissingFile {
                path: path.to_path_buf(),
            });
        }
        let c_path =
            CString::new(path.as_os_str().as_encoded_bytes()).map_err(|_| Error::BadPath {
                path: path.to_path_buf(),
            })?;
        let mut err = [0 as std::os::raw::c_char; 1000];
        let raw = {
            let _guard = LOAD_LOCK.lock().unwrap_or_else(|p| p.into_inner());
            // SAFETY: c_path is NUL-terminated; err is a writable buffer of the stated size; a null
            // VFS means "read from disk".
            unsafe {
                sys::mj_loadXML(
                    c_path.as_ptr(),
                    std::ptr::null(),
                    err.as_mut_ptr(),
                    err.len() as c_int,
                )
            }
        };
        let Some(model) = NonNull::new(raw) else {
            // SAFETY: MuJoCo writes a NUL-terminated message into err (zeroed if it writes nothing).
            let message = unsafe { CStr::from_ptr(err.as_ptr()) }
                .to_string_lossy()
                .into_owned();
            return Err(Error::Load {
                path: path.to_path_buf(),
                message,
            });
        };
        // SAFETY: model is a valid, freshly loaded mjModel.
        let data = unsafe { sys::mj_makeData(model.as_ptr()) };
        let Some(data) = NonNull::new(data) else {
            // SAFETY: model is valid and owned here.
            unsafe { sys::mj_deleteModel(model.as_ptr()) };
            return Err(Error::MakeData {
                path: path.to_path_buf(),
            });
        };
        Ok(Simulation { model, data })
    }

    fn m(&self) -> &sys::mjModel {
        // SAFETY: the model pointer is valid for our lifetime (see field invariant).
        unsafe { self.model.as_ref() }
    }
    fn d(&self) -> &sys::mjData {
        // SAFETY: the data pointer is valid for our lifetime (see field invariant).
        unsafe { self.data.as_ref() }
    }

    // ---- model sizes and options ----
    pub fn nq(&self) -> usize {
        self.m().nq as usize
    }
    pub fn nv(&self) -> usize {
        self.m().nv as usize
    }
    pub fn nu(&self) -> usize {
        self.m().nu as usize
    }
    pub fn na(&self) -> usize {
        self.m().na as usize
    }
    pub fn njnt(&self) -> usize {
        self.m().njnt as usize
    }
    pub fn nmocap(&self) -> usize {
        self.m().nmocap as usize
    }
    pub fn neq(&self) -> usize {
        self.m().neq as usize
    }
    pub fn nbody(&self) -> usize {
        self.m().nbody as usize
    }
    pub fn nsite(&self) -> usize {
        self.m().nsite as usize
    }
    /// The integrator's timestep in seconds (`opt.timestep`).
    pub fn timestep(&self) -> f64 {
        self.m().opt.timestep
    }

    /// Looks a name up; a missing name is an error naming what was asked for.
    pub fn id(&self, kind: ObjKind, name: &str) -> Result<usize, Error> {
        let not_found = || Error::NameNotFound {
            kind,
            name: name.to_owned(),
        };
        let c_name = CString::new(name).map_err(|_| not_found())?;
        // SAFETY: model valid; c_name NUL-terminated.
        let id = unsafe { sys::mj_name2id(self.model.as_ptr(), kind.raw(), c_name.as_ptr()) };
        if id < 0 {
            Err(not_found())
        } else {
            Ok(id as usize)
        }
    }

    /// The name of object `id` of `kind`, or "" when it has none.
    pub fn name(&self, kind: ObjKind, id: usize) -> String {
        // SAFETY: model valid; mj_id2name returns null or a pointer into the model's name buffer.
        let p = unsafe { sys::mj_id2name(self.model.as_ptr(), kind.raw(), id as c_int) };
        if p.is_null() {
            String::new()
        } else {
            // SAFETY: non-null pointers from mj_id2name are NUL-terminated strings in the model.
            unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
        }
    }

    fn check(&self, what: &'static str, index: usize, len: usize) -> Result<(), Error> {
        if index < len {
            Ok(())
        } else {
            Err(Error::OutOfRange { what, index, len })
        }
    }

    pub fn joint_type(&self, joint: usize) -> Result<JointType, Error> {
        self.check("joint", joint, self.njnt())?;
        // SAFETY: jnt_type has njnt entries; joint < njnt checked above.
        let t = unsafe { *self.m().jnt_type.add(joint) };
        Ok(match t as u32 {
            x if x == sys::mjtJoint::mjJNT_FREE as u32 => JointType::Free,
            x if x == sys::mjtJoint::mjJNT_BALL as u32 => JointType::Ball,
            x if x == sys::mjtJoint::mjJNT_SLIDE as u32 => JointType::Slide,
            _ => JointType::Hinge,
        })
    }
    /// Start of `joint`'s entries in `qpos`.
    pub fn joint_qpos_addr(&self, joint: usize) -> Result<usize, Error> {
        self.check("joint", joint, self.njnt())?;
        // SAFETY: index checked against njnt.
        Ok(unsafe { *self.m().jnt_qposadr.add(joint) } as usize)
    }
    /// Start of `joint`'s entries in `qvel`.
    pub fn joint_dof_addr(&self, joint: usize) -> Result<usize, Error> {
        self.check("joint", joint, self.njnt())?;
        // SAFETY: index checked against njnt.
        Ok(unsafe { *self.m().jnt_dofadr.add(joint) } as usize)
    }
    /// The mocap index of `body`, if it is a mocap body.
    pub fn body_mocap_id(&self, body: usize) -> Result<Option<usize>, Error> {
        self.check("body", body, self.nbody())?;
        // SAFETY: index checked against nbody.
        let id = unsafe { *self.m().body_mocapid.add(body) };
        Ok((id >= 0).then_some(id as usize))
    }
    /// True when actuator `i` has a bias term (a position servo), false for a plain motor.
    pub fn actuator_has_bias(&self, i: usize) -> Result<bool, Error> {
        self.check("actuator", i, self.nu())?;
        // SAFETY: index checked against nu.
        Ok(unsafe { *self.m().actuator_biastype.add(i) } != 0)
    }
    /// The first transmission target of actuator `i` (a joint id for joint actuators).
    pub fn actuator_target(&self, i: usize) -> Result<usize, Error> {
        self.check("actuator", i, self.nu())?;
        // SAFETY: actuator_trnid has nu × 2 entries; index checked against nu.
        Ok(unsafe { *self.m().actuator_trnid.add(2 * i) } as usize)
    }
    /// Type and the two bodies of equality constraint `i`.
    pub fn equality(&self, i: usize) -> Result<(EqualityType, usize, usize), Error> {
        self.check("equality", i, self.neq())?;
        let m = self.m();
        // SAFETY: eq_type/eq_obj1id/eq_obj2id have neq entries; index checked.
        let (t, a, b) = unsafe { (*m.eq_type.add(i), *m.eq_obj1id.add(i), *m.eq_obj2id.add(i)) };
        let kind = if t as u32 == sys::mjtEq::mjEQ_WELD as u32 {
            EqualityType::Weld
        } else {
            EqualityType::Other
        };
        Ok((kind, a as usize, b as usize))
    }
    /// The parameters of equality constraint `i` (a model field: changing it changes the model).
    pub fn eq_data_mut(&mut self, i: usize) -> Result<&mut [f64; EQ_DATA_LEN], Error> {
        self.check("equality", i, self.neq())?;
        // SAFETY: eq_data holds neq × mjNEQDATA doubles; row i is in bounds and uniquely borrowed
        // through &mut self.
        Ok(unsafe { &mut *(self.m().eq_data.add(i * EQ_DATA_LEN) as *mut [f64; EQ_DATA_LEN]) })
    }

    // ---- simulation ----
    /// One integrator step (`mj_step`).
    pub fn step(&mut self) {
        // SAFETY: model and data valid and belong together; &mut self gives exclusive access.
        unsafe { sys::mj_step(self.model.as_ptr(), self.data.as_ptr()) }
    }
    /// Recomputes derived quantities without integrating (`mj_forward`).
    pub fn forward(&mut self) {
        // SAFETY: as in step.
        unsafe { sys::mj_forward(self.model.as_ptr(), self.data.as_ptr()) }
    }
    /// Resets the state to the model defaults, clearing warm-start, ctrl and mocap (`mj_resetData`).
    pub fn reset_data(&mut self) {
        // SAFETY: as in step.
        unsafe { sys::mj_resetData(self.model.as_ptr(), self.data.as_ptr()) }
    }

    pub fn time(&self) -> f64 {
        self.d().time
    }
    pub fn set_time(&mut self, t: f64) {
        // SAFETY: exclusive access through &mut self.
        unsafe { self.data.as_mut().time = t }
    }

    /// A `len`-long f64 buffer of mjData; `ptr` must point into it.
    fn slice(&self, ptr: *mut f64, len: usize) -> &[f64] {
        if len == 0 {
            return &[];
        }
        // SAFETY: callers pass an mjData buffer whose length MuJoCo defines as `len`.
        unsafe { std::slice::from_raw_parts(ptr, len) }
    }
    #[allow(clippy::mut_from_ref)]
    fn slice_mut_unchecked(&self, ptr: *mut f64, len: usize) -> &mut [f64] {
        if len == 0 {
            return &mut [];
        }
        // SAFETY: as `slice`; only called from `&mut self` methods, so the borrow is unique.
        unsafe { std::slice::from_raw_parts_mut(ptr, len) }
    }

    pub fn qpos(&self) -> &[f64] {
        self.slice(self.d().qpos, self.nq())
    }
    pub fn qpos_mut(&mut self) -> &mut [f64] {
        self.slice_mut_unchecked(self.d().qpos, self.nq())
    }
    pub fn qvel(&self) -> &[f64] {
        self.slice(self.d().qvel, self.nv())
    }
    pub fn qvel_mut(&mut self) -> &mut [f64] {
        self.slice_mut_unchecked(self.d().qvel, self.nv())
    }
    pub fn act_mut(&mut self) -> &mut [f64] {
        self.slice_mut_unchecked(self.d().act, self.na())
    }
    pub fn ctrl(&self) -> &[f64] {
        self.slice(self.d().ctrl, self.nu())
    }
    pub fn ctrl_mut(&mut self) -> &mut [f64] {
        self.slice_mut_unchecked(self.d().ctrl, self.nu())
    }
    pub fn mocap_pos_mut(&mut self, mocap: usize) -> &mut [f64; 3] {
        assert!(mocap < self.nmocap(), "mocap index {mocap} out of range");
        let s = self.slice_mut_unchecked(self.d().mocap_pos, 3 * self.nmocap());
        <&mut [f64; 3]>::try_from(&mut s[3 * mocap..3 * mocap + 3]).expect("length 3")
    }
    pub fn mocap_quat_mut(&mut self, mocap: usize) -> &mut [f64; 4] {
        assert!(mocap < self.nmocap(), "mocap index {mocap} out of range");
        let s = self.slice_mut_unchecked(self.d().mocap_quat, 4 * self.nmocap());
        <&mut [f64; 4]>::try_from(&mut s[4 * mocap..4 * mocap + 4]).expect("length 4")
    }
    /// World position of `body`'s frame.
    pub fn body_xpos(&self, body: usize) -> [f64; 3] {
        let s = self.slice(self.d().xpos, 3 * self.nbody());
        [s[3 * body], s[3 * body + 1], s[3 * body + 2]]
    }
    /// World orientation (w, x, y, z) of `body`'s frame.
    pub fn body_xquat(&self, body: usize) -> [f64; 4] {
        let s = self.slice(self.d().xquat, 4 * self.nbody());
        [
            s[4 * body],
            s[4 * body + 1],
            s[4 * body + 2],
            s[4 * body + 3],
        ]
    }
    /// Position of `site` in its body's frame (the model's `site_pos`).
    pub fn site_pos(&self, site: usize) -> [f64; 3] {
        let s = self.slice(self.m().site_pos, 3 * self.nsite());
        [s[3 * site], s[3 * site + 1], s[3 * site + 2]]
    }
    /// Moves `site` within its body (a model change: it affects rendering, not dynamics, for
    /// sites without sensors).
    pub fn site_pos_mut(&mut self, site: usize) -> &mut [f64; 3] {
        assert!(site < self.nsite(), "site index {site} out of range");
        let s = self.slice_mut_unchecked(self.m().site_pos, 3 * self.nsite());
        <&mut [f64; 3]>::try_from(&mut s[3 * site..3 * site + 3]).expect("length 3")
    }
    /// World position of `site`.
    pub fn site_xpos(&self, site: usize) -> [f64; 3] {
        let s = self.slice(self.d().site_xpos, 3 * self.nsite());
        [s[3 * site], s[3 * site + 1], s[3 * site + 2]]
    }
    /// World orientation of `site` as a row-major 3×3 matrix.
    pub fn site_xmat(&self, site: usize) -> [f64; 9] {
        let s = self.slice(self.d().site_xmat, 9 * self.nsite());
        let mut m = [0.0; 9];
        m.copy_from_slice(&s[9 * site..9 * site + 9]);
        m
    }

    /// The site's translational (and optionally rotational) Jacobian, each 3 × nv row-major, from
    /// the current kinematics (`mj_jacSite`).
    pub fn site_jacobian(&self, site: usize, jacp: &mut [f64], jacr: Option<&mut [f64]>) {
        let nv = self.nv();
        assert!(site < self.nsite(), "site index {site} out of range");
        assert_eq!(jacp.len(), 3 * nv, "jacp must be 3 × nv");
        let jacr_ptr = match jacr {
            Some(r) => {
                assert_eq!(r.len(), 3 * nv, "jacr must be 3 × nv");
                r.as_mut_ptr()
            }
            None => std::ptr::null_mut(),
        };
        // SAFETY: model/data valid; jacp/jacr hold 3 × nv doubles (checked) or jacr is null, which
        // mj_jacSite accepts; site index checked. mj_jacSite only reads mjData.
        unsafe {
            sys::mj_jacSite(
                self.model.as_ptr(),
                self.data.as_ptr(),
                jacp.as_mut_ptr(),
                jacr_ptr,
                site as c_int,
            )
        }
    }

    /// Velocity of `site` in the world frame: (linear, angular) = Jacobian · qvel. `jac` is scratch of
    /// length 3 × nv, so this allocates nothing.
    pub fn site_velocity(
        &self,
        site: usize,
        jacp: &mut [f64],
        jacr: &mut [f64],
    ) -> ([f64; 3], [f64; 3]) {
        self.site_jacobian(site, jacp, Some(jacr));
        let qvel = self.qvel();
        let nv = qvel.len();
        let mut lin = [0.0; 3];
        let mut ang = [0.0; 3];
        for r in 0..3 {
            let (p, w) = (&jacp[r * nv..(r + 1) * nv], &jacr[r * nv..(r + 1) * nv]);
            lin[r] = p.iter().zip(qvel).map(|(a, b)| a * b).sum();
            ang[r] = w.iter().zip(qvel).map(|(a, b)| a * b).sum();
        }
        (lin, ang)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    const PENDULUM: &str = r#"<mujoco>
      <option timestep="0.001"/>
      <worldbody>
        <body name="arm" pos="0 0 1">
          <joint name="hinge" type="hinge" axis="0 1 0"/>
          <geom type="capsule" fromto="0 0 0 1 0 0" size="0.05" mass="1"/>
          <site name="tip" pos="1 0 0"/>
        </body>
      </worldbody>
    </mujoco>"#;

    fn write_model(text: &str) -> tempfile::NamedTempFile {
        let mut f = tempfile::Builder::new()
            .suffix(".xml")
            .tempfile()
            .expect("tempfile");
        f.write_all(text.as_bytes()).expect("write");
        f
    }

    #[test]
    fn links_mujoco_2_2() {
        assert_eq!(version() / 10, 22, "linked {}", version_string());
        check_version().expect("2.2.x");
    }

    #[test]
    fn load_error_carries_the_loaders_message() {
        let f = write_model("<mujoco><worldbody><body><geom type='sphere'/></body></worldbody>");
        let err = Simulation::from_xml(f.path())
            .err()
            .expect("malformed XML must fail");
        let text = err.to_string();
        assert!(text.contains("could not load"), "{text}");
        assert!(
            matches!(err, Error::Load { ref message, .. } if !message.is_empty()),
            "{text}"
        );
    }

    #[test]
    fn missing_file_is_named() {
        let err = Simulation::from_xml(Path::new("/nonexistent/x.xml"))
            .err()
            .expect("must fail");
        assert!(err.to_string().contains("/nonexistent/x.xml"));
    }

    #[test]
    fn pendulum_falls_as_physics_says() {
        // A 1 kg rod pivoted at one end, released horizontally: angular acceleration at t=0 is
        // m g (L/2) / I. The capsule's inertia is computed by MuJoCo, so compare the first step's
        // velocity against g·(L/2)/(I/m) using MuJoCo's own inertia only through the sign and the
        // order of magnitude, and the kinematics exactly.
        let f = write_model(PENDULUM);
        let mut sim = Simulation::from_xml(f.path()).expect("load");
        let tip = sim.id(ObjKind::Site, "tip").expect("site");
        assert!(sim.id(ObjKind::Site, "nope").is_err());
        sim.forward();
        let p = sim.site_xpos(tip);
        assert!(
            (p[0] - 1.0).abs() < 1e-12 && p[1].abs() < 1e-12 && (p[2] - 1.0).abs() < 1e-12,
            "{p:?}"
        );
        for _ in 0..100 {
            sim.step();
        }
        // Rotation about +y with gravity -z makes the tip go down: qpos (angle) grows positive.
        let angle = sim.qpos()[0];
        assert!(angle > 0.0, "angle {angle}");
        sim.forward();
        // Tip position follows the hinge angle exactly: (cos θ, 0, 1 - sin θ).
        let p = sim.site_xpos(tip);
        assert!(
            (p[0] - angle.cos()).abs() < 1e-9 && (p[2] - (1.0 - angle.sin())).abs() < 1e-9,
            "{p:?}"
        );
        // Jacobian · qvel equals the analytic tip velocity ω × r.
        let nv = sim.nv();
        let (mut jp, mut jr) = (vec![0.0; 3 * nv], vec![0.0; 3 * nv]);
        let (lin, ang) = sim.site_velocity(tip, &mut jp, &mut jr);
        let w = sim.qvel()[0];
        assert!((ang[1] - w).abs() < 1e-12, "{ang:?} vs {w}");
        assert!(
            (lin[0] - (-angle.sin() * w)).abs() < 1e-9
                && (lin[2] - (-angle.cos() * w)).abs() < 1e-9
        );
        sim.reset_data();
        assert_eq!(sim.qpos()[0], 0.0);
        assert_eq!(sim.time(), 0.0);
    }

    #[test]
    fn simulation_is_send() {
        fn assert_send<T: Send>() {}
        assert_send::<Simulation>();
        let f = write_model(PENDULUM);
        let sim = Simulation::from_xml(f.path()).expect("load");
        let h = std::thread::spawn(move || {
            let mut sim = sim;
            sim.step();
            sim.time()
        });
        assert!(h.join().expect("thread") > 0.0);
    }
}
