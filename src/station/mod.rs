//! The remote attendee's station (docs/design.md section 10): what its page shows of the room
//! (`view`, pure), the STUN and TURN servers its page is given (`ice`, pure), the rate limit of its control routes (`limit`, pure), its TLS (`tls`), video
//! and sound to viewers and the attendee's microphone back (`media`: H.264, and Opus from
//! `voice`, over WebRTC), the wall-clock stamp its latency is measured with (`stamp`), and its
//! HTTP shell (`http`: the page, the JSON API, the event stream, WHEP and WHIP). The actor that
//! wires it into the pipeline is `actors::remote_station`.

pub mod http;
pub mod ice;
pub mod limit;
pub mod media;
pub mod stamp;
pub mod tls;
pub mod view;
pub mod voice;
