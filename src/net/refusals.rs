//! Why a TLS handshake failed, in the words of rustls: Zenoh tells only its log (an agent's
//! listener drops the peer and logs it; a connecting session retries and logs each failure), so
//! a small `tracing` layer reads those two lines and hands them on, for the agent to say whom it
//! refused and for the launcher to say why it could not connect.

use std::fmt::Write as _;
use std::sync::{Arc, Mutex, OnceLock};

use tracing::field::{Field, Visit};
use tracing_subscriber::layer::{Context, SubscriberExt as _};
use tracing_subscriber::{Layer, filter::Targets};

/// Who wants to hear of each refusal (its text).
type OnRefusal = Arc<dyn Fn(&str) + Send + Sync>;

/// The last refusal seen by this process's sessions, and who wants to hear of each.
struct Watch {
    last: Mutex<Option<String>>,
    on_refusal: Mutex<Option<OnRefusal>>,
}

static WATCH: OnceLock<Watch> = OnceLock::new();

fn watch() -> &'static Watch {
    WATCH.get_or_init(|| {
        let layer = RefusalLayer.with_filter(
            Targets::new()
                .with_target("zenoh_link_tls", tracing::Level::WARN)
                .with_target("zenoh::net::runtime::orchestrator", tracing::Level::DEBUG),
        );
        // Only if no one else installed a subscriber first (a program linking muv may).
        let _ = tracing::subscriber::set_global_default(tracing_subscriber::registry().with(layer));
        Watch { last: Mutex::new(None), on_refusal: Mutex::new(None) }
    })
}

/// Starts listening to Zenoh's TLS refusals; `on_refusal` hears each (the rustls reason,
/// e.g. "invalid peer certificate: Expired"). Call before the session opens.
pub fn listen(on_refusal: impl Fn(&str) + Send + Sync + 'static) {
    let w = watch();
    if let Ok(mut f) = w.on_refusal.lock() {
        *f = Some(Arc::new(on_refusal));
    }
}

/// Starts recording refusals without a listener (a launcher reads [`last`] when it fails).
pub fn record() {
    watch();
}

/// The last refusal recorded, if any.
pub fn last() -> Option<String> {
    watch().last.lock().ok().and_then(|l| l.clone())
}

struct RefusalLayer;

impl<S: tracing::Subscriber> Layer<S> for RefusalLayer {
    fn on_event(&self, event: &tracing::Event<'_>, _: Context<'_, S>) {
        let mut message = Message(String::new());
        event.record(&mut message);
        let Some(reason) = refusal(event.metadata().target(), &message.0) else { return };
        let Some(w) = WATCH.get() else { return };
        if let Ok(mut last) = w.last.lock() {
            *last = Some(reason.clone());
        }
        let listener = w.on_refusal.lock().ok().and_then(|f| f.clone());
        if let Some(f) = listener {
            f(&reason);
        }
    }
}

/// The reason in one of Zenoh's lines about a failed TLS handshake, in words, with rustls'
/// own after it; `None` for every other line. The listener's lines (`zenoh_link_tls`) are its
/// refusals; of the connecting side's (the orchestrator's), each failed attempt.
fn refusal(target: &str, message: &str) -> Option<String> {
    let m = if target.starts_with("zenoh_link_tls") {
        message.split(". Hint:").next().unwrap_or(message)
    } else {
        // "Unable to connect to configured peer tls/…! <reason>. Retry in 1s."
        let rest = message.strip_prefix("Unable to connect to configured peer ")?;
        let (_, reason) = rest.split_once("! ")?;
        reason.split(". Retry in").next().unwrap_or(reason)
    };
    let m = super::reason(m);
    // Zenoh's "Can not create a new TLS link bound to IpAddress(…): " before rustls' words.
    let m = match m.find("invalid peer certificate") {
        Some(i) => m[i..].to_owned(),
        None => m,
    };
    let said = [
        ("UnknownIssuer", "its certificate is not signed by this side's authority (another fleet's?)"),
        ("BadSignature", "its certificate is not signed by this side's authority (another fleet's?)"),
        ("Expired", "its certificate has expired"),
        ("NotValidYet", "its certificate is not valid yet"),
        ("peer sent no certificates", "it holds no certificate (a peer without --tls?)"),
        ("received fatal alert", "it did not accept this side's certificate (another fleet's, or expired?)"),
        ("corrupt message", "it does not speak TLS (plain TCP, a peer without --tls?)"),
        ("InvalidContentType", "it does not speak TLS (plain TCP, a peer without --tls?)"),
    ];
    let words = said.iter().find(|(k, _)| m.contains(k)).map(|(_, w)| *w);
    match words {
        Some(w) => Some(format!("{w} ({m})")),
        None if target.starts_with("zenoh_link_tls") || m.contains("TLS") || m.contains("certificate") => Some(m),
        None => None,
    }
}

struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        }
    }

    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.0.push_str(value);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::refusal;

    #[test]
    fn says_why_in_words_and_keeps_the_reason() {
        let tls = "zenoh_link_tls::unicast";
        let r = refusal(tls, "invalid peer certificate: UnknownIssuer. Hint: increase the system open file limit.");
        assert_eq!(
            r.as_deref(),
            Some(
                "its certificate is not signed by this side's authority (another fleet's?) (invalid peer \
                 certificate: UnknownIssuer)"
            )
        );
        let orchestrator = "zenoh::net::runtime::orchestrator";
        let r = refusal(
            orchestrator,
            "Unable to connect to configured peer tls/127.0.0.1:7447! Can not create a new TLS link bound to \
             127.0.0.1: invalid peer certificate: Expired. Retry in 1s.",
        );
        assert_eq!(r.as_deref(), Some("its certificate has expired (invalid peer certificate: Expired)"));
        // Zenoh's other lines are not refusals, whatever they mention.
        assert_eq!(refusal(orchestrator, "Listener added: tls/127.0.0.1:7447"), None);
        assert_eq!(refusal(orchestrator, "Unable to connect to any of [Single(tls/127.0.0.1:7447)]. Timeout!"), None);
    }
}
