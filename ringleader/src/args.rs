//! Values of flags that clap parses through the types' own `FromStr`.

use common::ipc::WaitStrategy;
use common::placement::Layout;
use common::scenario::ClockMode;

pub fn parse_clock(s: &str) -> Result<ClockMode, String> {
    s.parse()
}

pub fn parse_wait(s: &str) -> Result<WaitStrategy, String> {
    s.parse()
}

pub fn parse_layout(s: &str) -> Result<Layout, String> {
    s.parse()
}

/// A `--cpus` list (one clap value, not many).
#[derive(Debug, Clone)]
pub struct CpuList(pub Vec<usize>);

pub fn parse_cpus(s: &str) -> Result<CpuList, String> {
    common::placement::parse_cpu_list(s).map(CpuList)
}
