"""The only modules that touch messages and files: schemas, bags, converters, PCM audio."""
