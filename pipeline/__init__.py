"""The offline preprocessing pipeline: raw datasets in, versioned Zarr/Parquet shards out."""
