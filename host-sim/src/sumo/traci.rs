//! A small TraCI client: the subset of SUMO's TCP protocol the co-simulation needs.
//!
//! Wire format (SUMO docs "TraCI/Protocol"), all integers big-endian:
//! - a *message* is a 4-byte total length (including itself) followed by commands;
//! - a *command* is a 1-byte length (including itself) — or 0 followed by a 4-byte length when
//!   it exceeds 255 — then a 1-byte command id and its content;
//! - every command is answered, in order, by a *status*: `[len][cmd id][result: 0x00 OK, 0x01 not
//!   implemented, 0xFF error][string description]`, possibly followed by a response command;
//! - strings are a 4-byte length and UTF-8 bytes; string lists a 4-byte count and strings;
//!   typed values carry a 1-byte type (0x0B double, 0x0C string, 0x0E string list, 0x01 2-D
//!   position = two doubles).
//!
//! Subscriptions (docs "TraCI/Object Variable Subscription"): `[begin: f64][end: f64][object id:
//! string][n: u8][variable ids: n × u8]`; the response `[len][0xd4+0x10 …][object id][n]` then per
//! variable `[var id][status][typed value]` comes at once and after every simulation step.

use std::io::{Read, Write};
use std::net::TcpStream;

use super::SumoError;

/// `getVersion`.
pub const CMD_GETVERSION: u8 = 0x00;
/// `simulationStep`.
pub const CMD_SIMSTEP: u8 = 0x02;
/// `close`.
pub const CMD_CLOSE: u8 = 0x7F;
/// Subscribe to vehicle variables.
pub const CMD_SUBSCRIBE_VEHICLE_VARIABLE: u8 = 0xd4;
/// Subscribe to simulation variables.
pub const CMD_SUBSCRIBE_SIM_VARIABLE: u8 = 0xdb;
/// Subscribe to person variables.
pub const CMD_SUBSCRIBE_PERSON_VARIABLE: u8 = 0xde;
/// Subscribe to the variables of every object of a domain around an edge (a context
/// subscription).
pub const CMD_SUBSCRIBE_EDGE_CONTEXT: u8 = 0x8a;
/// Get one vehicle variable.
pub const CMD_GET_VEHICLE_VARIABLE: u8 = 0xa4;
/// Get one person variable.
pub const CMD_GET_PERSON_VARIABLE: u8 = 0xae;
/// A subscription response's id is its command's id + 0x10.
pub const RESPONSE_OFFSET: u8 = 0x10;

/// Variable: speed (double).
pub const VAR_SPEED: u8 = 0x40;
/// Variable: position (2-D).
pub const VAR_POSITION: u8 = 0x42;
/// Variable: angle (double, degrees clockwise from north).
pub const VAR_ANGLE: u8 = 0x43;
/// Variable: length (double).
pub const VAR_LENGTH: u8 = 0x44;
/// Variable: vehicle class (string).
pub const VAR_VEHICLECLASS: u8 = 0x49;
/// Variable: width (double).
pub const VAR_WIDTH: u8 = 0x4d;
/// Variable: type id (string).
pub const VAR_TYPE: u8 = 0x4f;
/// Variable: acceleration (double).
pub const VAR_ACCELERATION: u8 = 0x72;
/// Simulation variable: ids of the vehicles that departed in the last step (string list).
pub const VAR_DEPARTED_VEHICLES_IDS: u8 = 0x74;
/// Simulation variable: ids of the persons that departed in the last step (string list).
pub const VAR_DEPARTED_PERSONS_IDS: u8 = 0x25;

/// Type tag: 2-D position.
pub const TYPE_POSITION_2D: u8 = 0x01;
/// Type tag: double.
pub const TYPE_DOUBLE: u8 = 0x0B;
/// Type tag: string.
pub const TYPE_STRING: u8 = 0x0C;
/// Type tag: string list.
pub const TYPE_STRINGLIST: u8 = 0x0E;

/// TraCI's `INVALID_DOUBLE_VALUE`: "no value" (e.g. the position of a teleporting vehicle).
pub const INVALID_DOUBLE: f64 = -1_073_741_824.0;
/// `begin`/`end` of a subscription that lasts the whole run (`INVALID_DOUBLE_VALUE`).
pub const ALWAYS: f64 = INVALID_DOUBLE;

/// A human name of a command id, for error messages.
pub fn command_name(id: u8) -> &'static str {
    match id {
        CMD_GETVERSION => "getVersion (0x00)",
        CMD_SIMSTEP => "simulationStep (0x02)",
        CMD_CLOSE => "close (0x7F)",
        CMD_SUBSCRIBE_VEHICLE_VARIABLE => "vehicle variable subscription (0xd4)",
        CMD_SUBSCRIBE_SIM_VARIABLE => "simulation variable subscription (0xdb)",
        CMD_SUBSCRIBE_PERSON_VARIABLE => "person variable subscription (0xde)",
        CMD_SUBSCRIBE_EDGE_CONTEXT => "edge context subscription (0x8a)",
        CMD_GET_VEHICLE_VARIABLE => "get vehicle variable (0xa4)",
        CMD_GET_PERSON_VARIABLE => "get person variable (0xae)",
        _ => "TraCI command",
    }
}

/// One command to send: id and encoded content.
#[derive(Clone, Debug, PartialEq)]
pub struct Command {
    /// Command id.
    pub id: u8,
    /// Content after the id.
    pub content: Vec<u8>,
}

impl Command {
    /// A command without content.
    pub fn bare(id: u8) -> Self {
        Command {
            id,
            content: Vec::new(),
        }
    }

    /// `simulationStep` to `target_s` (0 = exactly one step).
    pub fn simulation_step(target_s: f64) -> Self {
        Command {
            id: CMD_SIMSTEP,
            content: target_s.to_be_bytes().to_vec(),
        }
    }

    /// Get `variable` of `object` in the domain `cmd` (e.g. [`CMD_GET_VEHICLE_VARIABLE`]).
    pub fn get(cmd: u8, variable: u8, object: &str) -> Self {
        let mut content = Vec::with_capacity(5 + object.len());
        content.push(variable);
        put_string(&mut content, object);
        Command { id: cmd, content }
    }

    /// Subscribe to `variables` of every object of `domain` (its get command, e.g.
    /// [`CMD_GET_VEHICLE_VARIABLE`]) within `range_m` of `edge`, for the whole run.
    pub fn subscribe_edge_context(edge: &str, domain: u8, range_m: f64, variables: &[u8]) -> Self {
        let mut content = Vec::with_capacity(34 + edge.len() + variables.len());
        content.extend_from_slice(&ALWAYS.to_be_bytes());
        content.extend_from_slice(&ALWAYS.to_be_bytes());
        put_string(&mut content, edge);
        content.push(domain);
        content.extend_from_slice(&range_m.to_be_bytes());
        content.push(variables.len() as u8);
        content.extend_from_slice(variables);
        Command {
            id: CMD_SUBSCRIBE_EDGE_CONTEXT,
            content,
        }
    }

    /// Subscribe `object` of the domain `cmd` to `variables` for the whole run.
    pub fn subscribe(cmd: u8, object: &str, variables: &[u8]) -> Self {
        let mut content = Vec::with_capacity(25 + object.len() + variables.len());
        content.extend_from_slice(&ALWAYS.to_be_bytes());
        content.extend_from_slice(&ALWAYS.to_be_bytes());
        put_string(&mut content, object);
        content.push(variables.len() as u8);
        content.extend_from_slice(variables);
        Command { id: cmd, content }
    }

    fn encode_into(&self, out: &mut Vec<u8>) {
        let short = 2 + self.content.len();
        if short <= 255 {
            out.push(short as u8);
        } else {
            out.push(0);
            out.extend_from_slice(&((short + 4) as u32).to_be_bytes());
        }
        out.push(self.id);
        out.extend_from_slice(&self.content);
    }
}

fn put_string(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_be_bytes());
    out.extend_from_slice(s.as_bytes());
}

/// The whole message for `commands`: 4-byte length, then each command.
pub fn encode_message(commands: &[Command]) -> Vec<u8> {
    let mut out = vec![0; 4];
    for c in commands {
        c.encode_into(&mut out);
    }
    let len = out.len() as u32;
    out[..4].copy_from_slice(&len.to_be_bytes());
    out
}

/// A cursor over one reply message, whose errors name the command and the offset.
#[derive(Debug)]
pub struct Reply<'a> {
    bytes: &'a [u8],
    pos: usize,
    command: u8,
}

impl<'a> Reply<'a> {
    /// A cursor over `bytes`, the reply to `command`.
    pub fn new(bytes: &'a [u8], command: u8) -> Self {
        Reply {
            bytes,
            pos: 0,
            command,
        }
    }

    /// Switch the command named in errors (replies to batched commands).
    pub fn set_command(&mut self, command: u8) {
        self.command = command;
    }

    /// The cursor's offset, to come back to with [`Reply::seek`].
    pub fn position(&self) -> usize {
        self.pos
    }

    /// Move the cursor to `pos`, an offset [`Reply::position`] gave.
    pub fn seek(&mut self, pos: usize) {
        self.pos = pos.min(self.bytes.len());
    }

    /// Bytes left.
    pub fn remaining(&self) -> usize {
        self.bytes.len() - self.pos
    }

    /// A malformed-reply error at the current offset.
    pub fn malformed(&self, detail: impl Into<String>) -> SumoError {
        SumoError::Malformed {
            command: command_name(self.command).to_string(),
            offset: self.pos,
            detail: detail.into(),
        }
    }

    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], SumoError> {
        if self.remaining() < n {
            return Err(self.malformed(format!(
                "reply ends after {} more bytes, expected {n} for {what}",
                self.remaining()
            )));
        }
        let s = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    /// One byte.
    pub fn u8(&mut self, what: &str) -> Result<u8, SumoError> {
        Ok(self.take(1, what)?[0])
    }

    /// A big-endian `i32`.
    pub fn i32(&mut self, what: &str) -> Result<i32, SumoError> {
        let b = self.take(4, what)?;
        Ok(i32::from_be_bytes([b[0], b[1], b[2], b[3]]))
    }

    /// A big-endian `f64`.
    pub fn f64(&mut self, what: &str) -> Result<f64, SumoError> {
        let b = self.take(8, what)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(f64::from_be_bytes(a))
    }

    /// A length-prefixed UTF-8 string.
    pub fn string(&mut self, what: &str) -> Result<String, SumoError> {
        self.str(what).map(str::to_owned)
    }

    /// A length-prefixed UTF-8 string, borrowed from the reply.
    pub fn str(&mut self, what: &str) -> Result<&'a str, SumoError> {
        let at = self.pos;
        let n = self.i32(what)?;
        let n = usize::try_from(n)
            .map_err(|_| self.malformed(format!("negative length {n} of {what}")))?;
        let b = self.take(n, what)?;
        std::str::from_utf8(b).map_err(|_| SumoError::Malformed {
            command: command_name(self.command).to_string(),
            offset: at,
            detail: format!("{what} is not UTF-8"),
        })
    }

    /// A length-prefixed list of strings.
    pub fn string_list(&mut self, what: &str) -> Result<Vec<String>, SumoError> {
        let n = self.i32(what)?;
        let n = usize::try_from(n)
            .map_err(|_| self.malformed(format!("negative count {n} of {what}")))?;
        // Each string takes at least 4 bytes: a count beyond that is corrupt, not an allocation.
        if n > self.remaining() / 4 {
            return Err(self.malformed(format!(
                "{what} claims {n} strings in {} bytes",
                self.remaining()
            )));
        }
        (0..n).map(|_| self.string(what)).collect()
    }

    /// A command length (1 byte, or 0 and 4 bytes); returns the content length after the length
    /// field.
    pub fn command_length(&mut self) -> Result<usize, SumoError> {
        let short = self.u8("command length")?;
        if short > 0 {
            Ok(usize::from(short).saturating_sub(1))
        } else {
            let long = self.i32("extended command length")?;
            usize::try_from(long)
                .map(|l| l.saturating_sub(5))
                .map_err(|_| self.malformed(format!("negative command length {long}")))
        }
    }

    /// The status of a command: checks the echoed id and the result code.
    pub fn status(&mut self, expected: u8) -> Result<(), SumoError> {
        self.set_command(expected);
        self.command_length()?;
        let at = self.pos;
        let id = self.u8("status command id")?;
        if id != expected {
            return Err(SumoError::Malformed {
                command: command_name(expected).to_string(),
                offset: at,
                detail: format!("status is for command 0x{id:02x}, expected 0x{expected:02x}"),
            });
        }
        let result = self.u8("status result")?;
        let description = self.string("status description")?;
        match result {
            0x00 => Ok(()),
            0x01 => Err(SumoError::Refused {
                command: command_name(expected).into(),
                message: format!("not implemented: {description}"),
            }),
            _ => Err(SumoError::Refused {
                command: command_name(expected).into(),
                message: description,
            }),
        }
    }

    /// A typed value expected to be a double.
    pub fn typed_f64(&mut self, what: &str) -> Result<f64, SumoError> {
        self.expect_type(TYPE_DOUBLE, what)?;
        self.f64(what)
    }

    /// A typed value expected to be a string.
    pub fn typed_string(&mut self, what: &str) -> Result<String, SumoError> {
        self.expect_type(TYPE_STRING, what)?;
        self.string(what)
    }

    /// A typed value expected to be a string list.
    pub fn typed_string_list(&mut self, what: &str) -> Result<Vec<String>, SumoError> {
        self.expect_type(TYPE_STRINGLIST, what)?;
        self.string_list(what)
    }

    /// A typed value expected to be a 2-D position.
    pub fn typed_position(&mut self, what: &str) -> Result<(f64, f64), SumoError> {
        self.expect_type(TYPE_POSITION_2D, what)?;
        Ok((self.f64(what)?, self.f64(what)?))
    }

    fn expect_type(&mut self, tag: u8, what: &str) -> Result<(), SumoError> {
        let at = self.pos;
        let got = self.u8(what)?;
        if got == tag {
            Ok(())
        } else {
            Err(SumoError::Malformed {
                command: command_name(self.command).to_string(),
                offset: at,
                detail: format!("{what} has type tag 0x{got:02x}, expected 0x{tag:02x}"),
            })
        }
    }
}

/// One object's variable values from a subscription response.
#[derive(Clone, Debug, PartialEq)]
pub struct SubscriptionResult {
    /// The response id (command id + 0x10).
    pub response: u8,
    /// The object.
    pub object: String,
    /// `(variable id, value)` in the order SUMO sent them.
    pub values: Vec<(u8, Value)>,
}

/// One context-subscription response: every object of the domain in range, with its values.
#[derive(Clone, Debug, PartialEq)]
pub struct ContextResult {
    /// The domain's get command (e.g. [`CMD_GET_VEHICLE_VARIABLE`]).
    pub domain: u8,
    /// The objects, each as a [`SubscriptionResult`] (response `0x9a`).
    pub objects: Vec<SubscriptionResult>,
}

/// A decoded typed value.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// A double.
    Double(f64),
    /// A string.
    Str(String),
    /// A string list.
    StrList(Vec<String>),
    /// A 2-D position.
    Position(f64, f64),
    /// SUMO could not give the value (status ≠ 0); its message.
    Error(String),
}

impl Reply<'_> {
    /// One variable-subscription response.
    pub fn subscription(&mut self) -> Result<SubscriptionResult, SumoError> {
        self.command_length()?;
        let at = self.pos;
        let response = self.u8("subscription response id")?;
        if !matches!(
            response.wrapping_sub(RESPONSE_OFFSET),
            CMD_SUBSCRIBE_VEHICLE_VARIABLE
                | CMD_SUBSCRIBE_SIM_VARIABLE
                | CMD_SUBSCRIBE_PERSON_VARIABLE
        ) {
            return Err(SumoError::Malformed {
                command: command_name(self.command).to_string(),
                offset: at,
                detail: format!("unexpected subscription response 0x{response:02x} (we subscribe 0xd4, 0xdb, 0xde only)"),
            });
        }
        let object = self.string("subscribed object id")?;
        let n = self.u8("subscribed variable count")?;
        let values = self.variables(n)?;
        Ok(SubscriptionResult {
            response,
            object,
            values,
        })
    }

    /// `n` times `[var id][status][typed value]`.
    fn variables(&mut self, n: u8) -> Result<Vec<(u8, Value)>, SumoError> {
        let mut values = Vec::with_capacity(usize::from(n));
        for _ in 0..n {
            let var = self.u8("variable id")?;
            let status = self.u8("variable status")?;
            let value = if status != 0 {
                Value::Error(self.typed_string("variable error")?)
            } else {
                self.value(var)?
            };
            values.push((var, value));
        }
        Ok(values)
    }

    /// One edge-context subscription response: `[len][0x9a][edge][domain][n vars][n objects]`,
    /// then per object its id and `n vars` variables.
    pub fn context_subscription(&mut self) -> Result<ContextResult, SumoError> {
        self.command_length()?;
        let at = self.pos;
        let response = self.u8("subscription response id")?;
        if response != CMD_SUBSCRIBE_EDGE_CONTEXT.wrapping_add(RESPONSE_OFFSET) {
            return Err(SumoError::Malformed {
                command: command_name(self.command).to_string(),
                offset: at,
                detail: format!(
                    "unexpected subscription response 0x{response:02x} (we subscribe 0x8a only)"
                ),
            });
        }
        self.string("context object id")?;
        let domain = self.u8("context domain")?;
        let n = self.u8("context variable count")?;
        let count = self.i32("context object count")?;
        // Each object takes at least its id's 4 bytes: a count beyond that is corrupt.
        let count = usize::try_from(count)
            .ok()
            .filter(|&c| c <= self.remaining() / 4)
            .ok_or_else(|| {
                self.malformed(format!(
                    "{count} objects claimed in {} bytes",
                    self.remaining()
                ))
            })?;
        let mut objects = Vec::with_capacity(count);
        for _ in 0..count {
            objects.push(self.context_object(response, n)?);
        }
        Ok(ContextResult { domain, objects })
    }

    /// One object of a context-subscription response (`response` is the context's response
    /// id, `n` its variable count): its id and `n` variables.
    pub fn context_object(&mut self, response: u8, n: u8) -> Result<SubscriptionResult, SumoError> {
        let object = self.string("context object")?;
        let values = self.variables(n)?;
        Ok(SubscriptionResult {
            response,
            object,
            values,
        })
    }

    /// A typed value of variable `var` (for its error message).
    fn value(&mut self, var: u8) -> Result<Value, SumoError> {
        let at = self.pos;
        Ok(match self.u8("value type")? {
            TYPE_DOUBLE => Value::Double(self.f64("double")?),
            TYPE_STRING => Value::Str(self.string("string")?),
            TYPE_STRINGLIST => Value::StrList(self.string_list("string list")?),
            TYPE_POSITION_2D => Value::Position(self.f64("x")?, self.f64("y")?),
            other => {
                return Err(SumoError::Malformed {
                    command: command_name(self.command).to_string(),
                    offset: at,
                    detail: format!("variable 0x{var:02x} has unsupported type tag 0x{other:02x}"),
                })
            }
        })
    }

    /// The answer to [`Command::get`]`(cmd, var, object)` after its status: the response
    /// command `[len][cmd + 0x10][var][object][typed value]`.
    pub fn get_response(&mut self, cmd: u8, var: u8, object: &str) -> Result<Value, SumoError> {
        self.command_length()?;
        let at = self.pos;
        let response = self.u8("get response id")?;
        let got_var = self.u8("get response variable")?;
        let got_object = self.string("get response object id")?;
        if response != cmd.wrapping_add(RESPONSE_OFFSET) || got_var != var || got_object != object {
            return Err(SumoError::Malformed {
                command: command_name(self.command).to_string(),
                offset: at,
                detail: format!(
                    "response 0x{response:02x} for variable 0x{got_var:02x} of `{got_object}`, \
                     expected 0x{:02x} for 0x{var:02x} of `{object}`",
                    cmd.wrapping_add(RESPONSE_OFFSET)
                ),
            });
        }
        self.value(var)
    }
}

/// Largest TraCI reply accepted, bytes (see [`Connection::exchange`]).
pub const MAX_REPLY_BYTES: usize = 64 << 20;

/// A TCP connection to SUMO's TraCI server.
#[derive(Debug)]
pub struct Connection {
    stream: TcpStream,
    buffer: Vec<u8>,
}

impl Connection {
    /// Wrap a connected stream (Nagle off; its read timeout is the caller's).
    pub fn new(stream: TcpStream) -> Self {
        let _ = stream.set_nodelay(true);
        Connection {
            stream,
            buffer: Vec::new(),
        }
    }

    /// Send `commands` in one message and read the reply message (without its length field).
    /// I/O errors are returned raw, for the caller to diagnose (exited child vs. hang).
    pub fn exchange(&mut self, commands: &[Command]) -> std::io::Result<&[u8]> {
        self.stream.write_all(&encode_message(commands))?;
        let mut len = [0u8; 4];
        self.stream.read_exact(&mut len)?;
        let total = u32::from_be_bytes(len) as usize;
        if total < 4 {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("reply length {total} < 4"),
            ));
        }
        // Trust no length before allocating for it: 200 vehicles' subscriptions are a few
        // hundred kB, so a reply claiming more than this is malformed, not large.
        if total > MAX_REPLY_BYTES {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("reply length {total} > {MAX_REPLY_BYTES} bytes"),
            ));
        }
        self.buffer.resize(total - 4, 0);
        self.stream.read_exact(&mut self.buffer)?;
        Ok(&self.buffer)
    }

    /// Send `commands` without waiting for the reply (used for `close`).
    pub fn send_only(&mut self, commands: &[Command]) -> std::io::Result<()> {
        self.stream.write_all(&encode_message(commands))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_command_encodes_as_sumo_expects() {
        // [len 4+1+1+8 = 14][cmd len 10][0x02][f64 0.0]
        let m = encode_message(&[Command::simulation_step(0.0)]);
        assert_eq!(m, [0, 0, 0, 14, 10, 0x02, 0, 0, 0, 0, 0, 0, 0, 0]);
    }

    #[test]
    fn a_long_command_uses_the_extended_length() {
        let c = Command::subscribe(
            CMD_SUBSCRIBE_VEHICLE_VARIABLE,
            &"v".repeat(300),
            &[VAR_SPEED],
        );
        let m = encode_message(&[c]);
        // content = 8 + 8 + 4 + 300 + 1 + 1 = 322; command = 1 + 4 + 1 + 322 = 328.
        assert_eq!(
            &m[4..10],
            &[0, 0, 0, 1, 0x48, CMD_SUBSCRIBE_VEHICLE_VARIABLE]
        );
        assert_eq!(m.len(), 4 + 328);
    }

    #[test]
    fn an_error_status_carries_sumos_message_and_a_wrong_id_names_the_byte() {
        // [len 1+1+1+4+3 = 10][0x02][0xFF]["bad"]
        let bytes = [10, 0x02, 0xFF, 0, 0, 0, 3, b'b', b'a', b'd'];
        let err = Reply::new(&bytes, CMD_SIMSTEP)
            .status(CMD_SIMSTEP)
            .unwrap_err();
        assert_eq!(err.to_string(), "SUMO refused simulationStep (0x02): bad");
        let err = Reply::new(&bytes, CMD_GETVERSION)
            .status(CMD_GETVERSION)
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "malformed TraCI reply to getVersion (0x00) at byte 1: status is for command 0x02, expected 0x00"
        );
    }

    #[test]
    fn a_truncated_subscription_names_what_was_missing() {
        // [len][0xe4]["v0"][1 var][0x40][status 0][double tag] and then only 3 of 8 bytes.
        let bytes = [
            0, 0, 0, 0, 20, 0xe4, 0, 0, 0, 2, b'v', b'0', 1, 0x40, 0, 0x0B, 1, 2, 3,
        ];
        let err = Reply::new(&bytes, CMD_SIMSTEP).subscription().unwrap_err();
        assert_eq!(
            err.to_string(),
            "malformed TraCI reply to simulationStep (0x02) at byte 16: reply ends after 3 more bytes, expected 8 for double"
        );
    }
}
