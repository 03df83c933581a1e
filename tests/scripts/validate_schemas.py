"""Validates every JSON message of MCAP recordings against its channel's
own JSON schema, with the `jsonschema` package (an independent validator,
JSON Schema 2020-12), and that a schema declares every field a message
carries. Prints one line per file; exits 1 on the first file that fails.

usage: validate_schemas.py FILE.mcap...
"""
import json
import sys

from jsonschema import Draft202012Validator
from mcap.reader import make_reader


def main(paths):
    for path in paths:
        with open(path, "rb") as f:
            reader = make_reader(f)
            validators, counts = {}, {}
            for schema, channel, message in reader.iter_messages():
                if channel.message_encoding != "json":
                    continue
                if schema is None or schema.encoding != "jsonschema":
                    print(f"{path}: {channel.topic} has no JSON schema")
                    return 1
                v = validators.get(channel.id)
                if v is None:
                    spec = json.loads(schema.data)
                    Draft202012Validator.check_schema(spec)
                    v = validators[channel.id] = (Draft202012Validator(spec), set(spec.get("properties", {})))
                data = json.loads(message.data)
                errors = sorted(v[0].iter_errors(data), key=str)
                unknown = set(data) - v[1]
                if errors or unknown:
                    why = errors[0].message if errors else f"fields {sorted(unknown)} not in the schema"
                    print(f"{path}: {channel.topic} at {message.log_time} ns: {why}: {message.data[:200]!r}")
                    return 1
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
        print(f"{path}: " + ", ".join(f"{t} {n}" for t, n in sorted(counts.items())))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
