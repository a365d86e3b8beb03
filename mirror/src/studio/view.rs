//! Where a studio shows the geometry it has: a viewer, a recording, a WebXR page, several of
//! them, nothing.

use meshtwin::{Geometry, Scene};
use meshtwin_vr::VrServer;

use crate::error::{MirrorError, Result};

/// Something a studio shows each geometry on (the Rerun view with the `rerun` feature, the
/// WebXR page of [`VrView`]).
pub trait View: Send {
    /// Shows the geometry of frame `seq` (time `t`, seconds) of `scene`.
    fn show(&mut self, scene: &Scene, seq: u64, t: f64, geometry: &Geometry) -> Result<()>;

    /// Writes or sends everything shown so far.
    fn flush(&mut self) -> Result<()> {
        Ok(())
    }
}

/// The WebXR page (`meshtwin-vr`): each geometry goes to every connected headset or browser
/// over its WebSocket; a slow page never holds the studio up (it gets the latest shape).
pub struct VrView {
    server: VrServer,
}

impl VrView {
    /// Serves the page for `scene` on `addr` (e.g. `127.0.0.1:8090`; port 0 for a free one).
    pub fn start(addr: &str, scene: Scene) -> Result<Self> {
        let server = VrServer::start(addr, scene)
            .map_err(|e| MirrorError::Config(format!("WebXR page on {addr}: {e}")))?;
        Ok(VrView { server })
    }

    /// The page's address, to open in a headset's browser.
    pub fn url(&self) -> String {
        self.server.url()
    }
}

impl View for VrView {
    fn show(&mut self, _scene: &Scene, _seq: u64, _t: f64, geometry: &Geometry) -> Result<()> {
        self.server
            .publish(geometry)
            .map(|_| ())
            .map_err(|e| MirrorError::Source(format!("WebXR page: {e}")))
    }
}

/// Several views at once, each shown every geometry in turn.
pub struct Views(pub Vec<Box<dyn View>>);

impl View for Views {
    fn show(&mut self, scene: &Scene, seq: u64, t: f64, geometry: &Geometry) -> Result<()> {
        for v in &mut self.0 {
            v.show(scene, seq, t, geometry)?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        for v in &mut self.0 {
            v.flush()?;
        }
        Ok(())
    }
}
