"""Decode the log's Foxglove channels as Foxglove does: with the protobuf schema (a
FileDescriptorSet from the foxglove-sdk) stored in the MCAP file, by Google's protobuf runtime."""

from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory
from mcap.reader import make_reader


def decode_foxglove(path) -> dict[str, list[dict]]:
    """topic -> every message of the protobuf channels, as dicts (protobuf's JSON mapping, field names kept)."""
    out: dict[str, list[dict]] = {}
    classes = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding != "protobuf":
                continue
            if schema.id not in classes:
                assert schema.encoding == "protobuf", schema.encoding
                pool = descriptor_pool.DescriptorPool()
                files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
                for fd in files.file:
                    pool.Add(fd)
                classes[schema.id] = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
            decoded = classes[schema.id].FromString(message.data)
            as_dict = json_format.MessageToDict(
                decoded, preserving_proto_field_name=True, always_print_fields_with_no_presence=True
            )
            out.setdefault(channel.topic, []).append(as_dict)
    return out
