//! Offscreen rendering of a [`Simulation`] with MuJoCo's own renderer, without a display or GPU:
//! an EGL context (Mesa's software rasteriser where there is no GPU) made current on this thread,
//! MuJoCo's offscreen framebuffer, RGB pixels read back. Debian's `libmujoco.so` does not link
//! libGL; it loads the GL functions at run time from the context that is current.

use std::os::raw::c_int;

use khronos_egl as egl;
use mujoco_sys as sys;

use crate::Simulation;

/// `EGL_PLATFORM_SURFACELESS_MESA`: a display with no window system, for headless machines.
const PLATFORM_SURFACELESS_MESA: egl::Enum = 0x31DD;
/// Geometry slots of the scene; the Fetch scenes use a few hundred.
const MAX_GEOMS: c_int = 2000;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RenderError {
    #[error(
        "cannot load libEGL ({0}); offscreen rendering needs EGL: \
         `apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri`"
    )]
    NoEgl(String),
    #[error("EGL {what} failed: {error}")]
    Egl {
        what: &'static str,
        error: egl::Error,
    },
    #[error("EGL offers no OpenGL configuration")]
    NoConfig,
    #[error("MuJoCo could not make its render context for {width}x{height} (no OpenGL?)")]
    Context { width: usize, height: usize },
    #[error("frame size {width}x{height} must be between 1x1 and 4096x4096")]
    Size { width: usize, height: usize },
}

fn egl_err(what: &'static str) -> impl FnOnce(egl::Error) -> RenderError {
    move |error| RenderError::Egl { what, error }
}

/// A free camera looking at `lookat`, as `mjvCamera` describes it (degrees, metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub distance: f64,
    pub azimuth: f64,
    pub elevation: f64,
    pub lookat: [f64; 3],
}

/// An EGL display with a current OpenGL context; torn down in `Drop`.
struct GlContext {
    egl: egl::DynamicInstance<egl::EGL1_5>,
    display: egl::Display,
    context: egl::Context,
    surface: Option<egl::Surface>,
}

impl GlContext {
    fn new() -> Result<Self, RenderError> {
        // SAFETY: libEGL.so.1 is the Khronos EGL ABI (glvnd's dispatcher on Debian).
        let egl = unsafe { egl::DynamicInstance::<egl::EGL1_5>::load_required() }
            .map_err(|e| RenderError::NoEgl(e.to_string()))?;
        // SAFETY: the surfaceless platform takes EGL_DEFAULT_DISPLAY and no attributes; the
        // default display is the fallback where that platform is missing.
        let display = unsafe {
            egl.get_platform_display(
                PLATFORM_SURFACELESS_MESA,
                egl::DEFAULT_DISPLAY,
                &[egl::ATTRIB_NONE],
            )
        }
        .or_else(|_| unsafe { egl.get_display(egl::DEFAULT_DISPLAY) }.ok_or(egl::Error::BadDisplay))
        .map_err(egl_err("get display"))?;
        egl.initialize(display).map_err(egl_err("initialize"))?;
        egl.bind_api(egl::OPENGL_API)
            .map_err(egl_err("bind OpenGL"))?;
        // Colour and depth live in MuJoCo's own framebuffer object, so any OpenGL config does;
        // the surface type must be named, as EGL's default (windows) exists on no headless display.
        let attributes = [
            egl::SURFACE_TYPE,
            egl::PBUFFER_BIT,
            egl::RENDERABLE_TYPE,
            egl::OPENGL_BIT,
            egl::NONE,
        ];
        let config = egl
            .choose_first_config(display, &attributes)
            .map_err(egl_err("choose config"))?
            .ok_or(RenderError::NoConfig)?;
        let context = egl
            .create_context(display, config, None, &[egl::NONE])
            .map_err(egl_err("create context"))?;
        // MuJoCo draws into its own framebuffer object: a surfaceless context is enough, and a
        // 1×1 pbuffer stands in where surfaceless contexts are not offered.
        let mut gl = GlContext {
            egl,
            display,
            context,
            surface: None,
        };
        if gl
            .egl
            .make_current(display, None, None, Some(context))
            .is_err()
        {
            let pbuffer = [egl::WIDTH, 1, egl::HEIGHT, 1, egl::NONE];
            let surface = gl
                .egl
                .create_pbuffer_surface(display, config, &pbuffer)
                .map_err(egl_err("create pbuffer"))?;
            gl.surface = Some(surface);
            gl.egl
                .make_current(display, Some(surface), Some(surface), Some(context))
                .map_err(egl_err("make current"))?;
        }
        Ok(gl)
    }
}

impl Drop for GlContext {
    fn drop(&mut self) {
        let _ = self.egl.make_current(self.display, None, None, None);
        if let Some(s) = self.surface {
            let _ = self.egl.destroy_surface(self.display, s);
        }
        let _ = self.egl.destroy_context(self.display, self.context);
        let _ = self.egl.terminate(self.display);
    }
}

/// Renders frames of one model at a fixed size. It owns an OpenGL context current on the thread
/// that made it, so it is neither `Send` nor `Sync` (its raw pointers see to that).
pub struct Renderer {
    // Field order is drop order: MuJoCo's GPU objects go before the context they live in.
    scene: Box<sys::mjvScene>,
    context: Box<sys::mjrContext>,
    option: sys::mjvOption,
    /// Held for its `Drop`: the context every MuJoCo call above runs in.
    _gl: GlContext,
    width: usize,
    height: usize,
    /// Bottom-up rows as OpenGL reads them, then the top-down frame handed out.
    raw: Vec<u8>,
    frame: Vec<u8>,
}

impl Renderer {
    /// A renderer for `sim`'s model (widens the model's offscreen buffer when the frame is larger).
    pub fn new(sim: &mut Simulation, width: usize, height: usize) -> Result<Self, RenderError> {
        if !(1..=4096).contains(&width) || !(1..=4096).contains(&height) {
            return Err(RenderError::Size { width, height });
        }
        let gl = GlContext::new()?;
        // SAFETY: the model pointer is valid and exclusively ours through `&mut sim`; the global
        // offscreen size is read by mjr_makeContext only.
        let model = unsafe { sim.model.as_mut() };
        let global = &mut model.vis.global;
        global.offwidth = global.offwidth.max(width as c_int);
        global.offheight = global.offheight.max(height as c_int);
        // SAFETY: mjvScene, mjrContext and mjvOption are plain C structs that their `default`
        // functions fully initialise; zeroed memory is the state those functions expect.
        let (mut scene, mut context, mut option): (
            Box<sys::mjvScene>,
            Box<sys::mjrContext>,
            sys::mjvOption,
        ) = unsafe {
            (
                Box::new(std::mem::zeroed()),
                Box::new(std::mem::zeroed()),
                std::mem::zeroed(),
            )
        };
        // SAFETY: every pointer is to an initialised struct above; the model is valid and a GL
        // context is current on this thread (GlContext::new).
        unsafe {
            sys::mjv_defaultOption(&mut option);
            sys::mjv_defaultScene(scene.as_mut());
            sys::mjr_defaultContext(context.as_mut());
            sys::mjv_makeScene(model, scene.as_mut(), MAX_GEOMS);
            sys::mjr_makeContext(
                model,
                context.as_mut(),
                sys::mjtFontScale::mjFONTSCALE_100 as c_int,
            );
            sys::mjr_setBuffer(
                sys::mjtFramebuffer::mjFB_OFFSCREEN as c_int,
                context.as_mut(),
            );
        }
        let renderer = Renderer {
            scene,
            context,
            option,
            _gl: gl,
            width,
            height,
            raw: vec![0; width * height * 3],
            frame: vec![0; width * height * 3],
        };
        if renderer.context.currentBuffer != sys::mjtFramebuffer::mjFB_OFFSCREEN as c_int
            || renderer.context.offWidth < width as c_int
        {
            return Err(RenderError::Context { width, height });
        }
        Ok(renderer)
    }

    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Renders `sim`'s current state from `camera`; returns RGB bytes, rows top to bottom.
    pub fn render(&mut self, sim: &Simulation, camera: &Camera) -> &[u8] {
        // SAFETY: a zeroed mjvCamera is valid input to mjv_defaultCamera.
        let mut cam: sys::mjvCamera = unsafe { std::mem::zeroed() };
        // SAFETY: cam is a valid struct owned here.
        unsafe { sys::mjv_defaultCamera(&mut cam) };
        cam.type_ = sys::mjtCamera::mjCAMERA_FREE as c_int;
        cam.distance = camera.distance;
        cam.azimuth = camera.azimuth;
        cam.elevation = camera.elevation;
        cam.lookat = camera.lookat;
        let viewport = sys::mjrRect {
            left: 0,
            bottom: 0,
            width: self.width as c_int,
            height: self.height as c_int,
        };
        // SAFETY: model and data are valid (sim's invariants); the scene was made for a model of
        // the same file; the GL context is current on this thread (the renderer is !Send); raw
        // holds width × height × 3 bytes and no depth is requested.
        unsafe {
            sys::mjv_updateScene(
                sim.model.as_ptr(),
                sim.data.as_ptr(),
                &self.option,
                std::ptr::null(),
                &mut cam,
                sys::mjtCatBit::mjCAT_ALL as c_int,
                self.scene.as_mut(),
            );
            sys::mjr_render(viewport, self.scene.as_mut(), self.context.as_ref());
            sys::mjr_readPixels(
                self.raw.as_mut_ptr(),
                std::ptr::null_mut(),
                viewport,
                self.context.as_ref(),
            );
        }
        let row = self.width * 3;
        for (dst, src) in self
            .frame
            .chunks_exact_mut(row)
            .zip(self.raw.chunks_exact(row).rev())
        {
            dst.copy_from_slice(src);
        }
        &self.frame
    }
}

impl Drop for Renderer {
    fn drop(&mut self) {
        // SAFETY: both were made in `new` with the context in `self._gl`, still current here
        // (self._gl drops after this body).
        unsafe {
            sys::mjr_freeContext(self.context.as_mut());
            sys::mjv_freeScene(self.scene.as_mut());
        }
    }
}
