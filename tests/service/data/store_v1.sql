BEGIN TRANSACTION;
CREATE TABLE buffers (
    name TEXT PRIMARY KEY,
    dim INTEGER NOT NULL,
    num_actions INTEGER NOT NULL,
    capacity INTEGER NOT NULL,
    state_dim INTEGER,
    created_at REAL NOT NULL,
    next_id INTEGER NOT NULL,
    inserted_total INTEGER NOT NULL DEFAULT 0,
    evicted_total INTEGER NOT NULL DEFAULT 0,
    relabeled_total INTEGER NOT NULL DEFAULT 0,
    queries_total INTEGER NOT NULL DEFAULT 0
);
INSERT INTO "buffers" VALUES('legacy',4,3,8,2,1.79790705791902780531e+09,4,3,0,1,1);
CREATE TABLE entries (
    buffer TEXT NOT NULL,
    id INTEGER NOT NULL,
    key BLOB NOT NULL,
    action INTEGER NOT NULL,
    q REAL NOT NULL,
    advantage REAL,
    source TEXT NOT NULL,
    agent_id TEXT,
    episode_id TEXT,
    step INTEGER,
    state BLOB,
    meta TEXT,
    created_at REAL NOT NULL,
    PRIMARY KEY (buffer, id)
);
INSERT INTO "entries" VALUES('legacy',1,X'0000803F000000000000000000000000',0,0.5,NULL,'train','robot-1','ep-1',3,X'CDCCCC3DCDCC4C3E','{"scene":{"version":1,"robot":{"radius":0.3}}}',1.79790705792023563385e+09);
INSERT INTO "entries" VALUES('legacy',2,X'000000000000803F0000000000000000',1,-1.0,NULL,'train','robot-1','ep-1',4,NULL,NULL,1.79790705792023563385e+09);
INSERT INTO "entries" VALUES('legacy',3,X'0000003F0000003F0000000000000000',2,1.0,NULL,'train','robot-1','ep-2',9,NULL,'{"note":"x"}',1.79790705792023563385e+09);
CREATE TABLE idempotency (
    buffer TEXT NOT NULL,
    key TEXT NOT NULL,
    response TEXT NOT NULL,
    at REAL NOT NULL,
    PRIMARY KEY (buffer, key)
);
INSERT INTO "idempotency" VALUES('legacy','first-batch','{"ids": [1, 2, 3], "evicted": []}',1.79790705792023563385e+09);
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
INSERT INTO "meta" VALUES('schema_version','1');
CREATE TABLE relabels (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    buffer TEXT NOT NULL,
    entry_id INTEGER NOT NULL,
    old_q REAL NOT NULL,
    new_q REAL NOT NULL,
    who TEXT NOT NULL,
    at REAL NOT NULL,
    reason TEXT NOT NULL
);
INSERT INTO "relabels" VALUES(1,'legacy',2,-0.25,-1.0,'alice',1.79790705792140054707e+09,'human collision');
CREATE INDEX relabels_by_entry ON relabels (buffer, entry_id);
DELETE FROM "sqlite_sequence";
INSERT INTO "sqlite_sequence" VALUES('relabels',1);
COMMIT;
