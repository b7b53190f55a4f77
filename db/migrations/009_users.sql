-- tiltbench schema version 9: people (issue 31).
--
-- Who may do what on the station: users with a role (operator: start,
-- pause, resume, abort, answer prompts; engineer: also review and sign;
-- admin: also users and the station), a password and an optional bench PIN,
-- both Argon2id (libsodium's crypto_pwhash_str form, "$argon2id$v=19$...").
-- A user is never deleted (the audit log and the runs name them): disabled.
-- Repeated failed sign-ins lock the user until `locked_until_utc`.
CREATE TABLE users (
  id               INTEGER PRIMARY KEY,
  name             TEXT NOT NULL UNIQUE,
  role             TEXT NOT NULL CHECK (role IN ('operator', 'engineer', 'admin')),
  password_hash    TEXT NOT NULL,
  pin_hash         TEXT,                           -- NULL: no PIN
  disabled         INTEGER NOT NULL DEFAULT 0,
  failed_logins    INTEGER NOT NULL DEFAULT 0,     -- in a row, since the last success
  locked_until_utc TEXT NOT NULL DEFAULT '',       -- '' : not locked
  created_utc      TEXT NOT NULL,
  last_login_utc   TEXT NOT NULL DEFAULT ''
);
CREATE TRIGGER users_never_deleted BEFORE DELETE ON users
  BEGIN SELECT RAISE(ABORT, 'a user is never deleted (the records name them): disable them'); END;

-- Bearer credentials of users: API tokens for scripts (kind api, no expiry)
-- and the web page's sign-ins (session: a password's; pin_session: a PIN's,
-- operator privileges only). Only the SHA-256 of a token is kept.
CREATE TABLE user_tokens (
  id           INTEGER PRIMARY KEY,
  user_id      INTEGER NOT NULL REFERENCES users(id),
  kind         TEXT NOT NULL CHECK (kind IN ('api', 'session', 'pin_session')),
  token_sha256 TEXT NOT NULL UNIQUE,
  label        TEXT NOT NULL DEFAULT '',
  created_utc  TEXT NOT NULL,
  expires_utc  TEXT NOT NULL DEFAULT '',           -- '' : never
  revoked      INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX user_tokens_user ON user_tokens(user_id, id);

-- Who asked (the audit log) and who started a run, by name ('' before version 9,
-- and for a request made with the token file: "token-file").
ALTER TABLE audit ADD COLUMN user_name TEXT NOT NULL DEFAULT '';
ALTER TABLE runs ADD COLUMN started_by TEXT NOT NULL DEFAULT '';
