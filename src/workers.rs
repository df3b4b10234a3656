//! Background workers of a running server: the UFTP outbox (and, on start, the processing of
//! UFTP messages received before a restart).

use crate::uftp::{UftpState, agent};

/// Running workers; stopped when the server stops.
pub struct Workers {
    outbox: Option<tokio::task::JoinHandle<()>>,
}

/// Starts the workers the configuration asks for.
pub async fn start(uftp: UftpState) -> anyhow::Result<Workers> {
    if uftp.agent.is_none() {
        return Ok(Workers { outbox: None });
    }
    let resumed = agent::resume(&uftp).await?;
    if resumed > 0 {
        tracing::info!(
            resumed,
            "UFTP messages received before the restart are processed again"
        );
    }
    Ok(Workers {
        outbox: Some(tokio::spawn(agent::run_outbox(uftp))),
    })
}

impl Workers {
    pub fn stop(self) {
        if let Some(outbox) = self.outbox {
            outbox.abort();
        }
    }
}
