"""MRPT ``CSimpleDatabase`` legacy files: XML, binary and gzip, both directions."""
