//! The codec of every generated `spade.v1` client and server: tonic-prost's, except that a
//! message is decoded from one contiguous slice.
//!
//! tonic hands a decoder the whole message in a `BytesMut` behind its `DecodeBuf`; prost reading
//! it as a `Buf` pays `BytesMut::advance` on every field, and a cross-city route has hundreds of
//! poses of six fields each: decoding from a slice is faster (the gRPC suite's route decoding,
//! BENCHMARKS.md). The bytes and the messages are the same.

use std::marker::PhantomData;

use prost::Message;
use prost::bytes::Buf;
use tonic::Status;
use tonic::codec::{BufferSettings, Codec, DecodeBuf, Decoder};
use tonic_prost::{ProstCodec, ProstEncoder};

/// tonic-prost's [`ProstCodec`] with a decoder that reads a message from one slice.
#[derive(Debug, Clone)]
pub struct SpadeCodec<T, U> {
    _types: PhantomData<(T, U)>,
}

impl<T, U> Default for SpadeCodec<T, U> {
    fn default() -> Self {
        SpadeCodec {
            _types: PhantomData,
        }
    }
}

impl<T, U> Codec for SpadeCodec<T, U>
where
    T: Message + Send + 'static,
    U: Message + Default + Send + 'static,
{
    type Encode = T;
    type Decode = U;
    type Encoder = ProstEncoder<T>;
    type Decoder = SliceDecoder<U>;

    fn encoder(&mut self) -> Self::Encoder {
        ProstCodec::<T, U>::raw_encoder(BufferSettings::default())
    }

    fn decoder(&mut self) -> Self::Decoder {
        SliceDecoder { _type: PhantomData }
    }
}

/// Decodes `U` from the message's bytes as one slice when tonic holds them so (it always does
/// for a whole message), else through the buffer as tonic-prost does.
#[derive(Debug, Clone)]
pub struct SliceDecoder<U> {
    _type: PhantomData<U>,
}

impl<U: Message + Default> Decoder for SliceDecoder<U> {
    type Item = U;
    type Error = Status;

    fn decode(&mut self, buf: &mut DecodeBuf<'_>) -> Result<Option<U>, Status> {
        decode_whole(buf).map(Some)
    }

    fn buffer_settings(&self) -> BufferSettings {
        BufferSettings::default()
    }
}

/// Decodes the whole of `buf`: from its first chunk when that is all of it, else through the
/// buffer.
fn decode_whole<U: Message + Default, B: Buf>(buf: &mut B) -> Result<U, Status> {
    let len = buf.remaining();
    if buf.chunk().len() == len {
        let item = U::decode(buf.chunk()).map_err(decode_error)?;
        buf.advance(len);
        Ok(item)
    } else {
        U::decode(buf).map_err(decode_error)
    }
}

/// As tonic-prost: a message that does not parse is INTERNAL.
fn decode_error(error: prost::DecodeError) -> Status {
    Status::internal(error.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::v1;

    fn route() -> v1::Route {
        v1::Route {
            cost_m: 12.5,
            segments: vec![v1::Segment {
                from_target_id: 1,
                to_target_id: 2,
                level_ids: vec![3, 4],
                poses: (0..100)
                    .map(|i| v1::RoutePose {
                        pose_id: i,
                        level_id: 3,
                        target_id: 1,
                        position: Some(v1::Vec3 {
                            x: i as f64,
                            y: -1.5,
                            z: 0.25,
                        }),
                        via_edge_id: i + 1000,
                        edge_cost_m: 0.5,
                    })
                    .collect(),
            }],
            ..v1::Route::default()
        }
    }

    #[test]
    fn a_message_decodes_from_the_slice_as_prost_decodes_it() {
        let route = route();
        let bytes = route.encode_to_vec();
        let mut buffer = prost::bytes::BytesMut::from(bytes.as_slice());
        let decoded: v1::Route = decode_whole(&mut buffer).expect("decodes");
        assert_eq!(decoded, route);
        assert!(buffer.is_empty(), "the message's bytes are consumed");
        // In two pieces: through the buffer, the same message.
        let (head, tail) = bytes.split_at(bytes.len() / 2);
        let mut pieces = Buf::chain(head, tail);
        let decoded: v1::Route = decode_whole(&mut pieces).expect("decodes");
        assert_eq!(decoded, route);
        assert_eq!(pieces.remaining(), 0);
    }

    #[test]
    fn a_damaged_message_is_internal() {
        let mut bytes = route().encode_to_vec();
        bytes.truncate(bytes.len() - 3);
        let error = decode_whole::<v1::Route, _>(&mut bytes.as_slice()).expect_err("truncated");
        assert_eq!(error.code(), tonic::Code::Internal);
        let mut pieces = Buf::chain(&bytes[..10], &bytes[10..]);
        let error = decode_whole::<v1::Route, _>(&mut pieces).expect_err("truncated");
        assert_eq!(error.code(), tonic::Code::Internal);
    }
}
