"""The MCAP flight log: topics and schemas, the writer, the reader."""
