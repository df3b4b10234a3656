-- Season evaluations run as jobs; their results and pictures are stored when they finish.
CREATE TABLE evaluations (
    id TEXT PRIMARY KEY NOT NULL,
    building_id TEXT NOT NULL REFERENCES buildings(id),
    spec TEXT NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('queued', 'running', 'done', 'failed', 'cancelled')),
    progress DOUBLE PRECISION NOT NULL DEFAULT 0,
    error TEXT,
    results TEXT,
    report TEXT,
    kpis_csv TEXT,
    days_csv TEXT,
    created_at TEXT NOT NULL,
    updated_at TEXT NOT NULL
);

CREATE TABLE evaluation_plots (
    evaluation_id TEXT NOT NULL REFERENCES evaluations(id),
    name TEXT NOT NULL,
    format TEXT NOT NULL,
    bytes BYTEA NOT NULL,
    PRIMARY KEY (evaluation_id, name, format)
);
