//! Sensor ingestion: validation and fixed-rate `SensorSample`s (filled by the HIL-stack issue).
