"""MAVLink, both sides of the wire: transports by URL, framing (with the fast framer), the HIL
codec, parameter store, field checks, tlogs, and pymavlink's client on any transport."""
