//! Shared by the env integration tests: the verified asset directory, or a failure that says how
//! to install it (never a silent skip).

use fetch_env::Assets;

pub fn assets() -> Assets {
    Assets::locate().unwrap_or_else(|e| panic!("these tests need the Fetch assets: {e}"))
}
