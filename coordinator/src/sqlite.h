// A thin RAII layer over SQLite's C API for the ledger: one connection,
// prepared statements with positional binds, transactions, and every SQLite
// error turned into a Status that names the statement and SQLite's message.
// Not thread-safe: the ledger serialises its callers.
#ifndef HILUMI_COORDINATOR_SRC_SQLITE_H_
#define HILUMI_COORDINATOR_SRC_SQLITE_H_

#include <sqlite3.h>

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "hilumi/base/status.h"

namespace hilumi::coordinator::sql {

class Statement;

class Database {
 public:
  // Opens (creating if asked) the database file. `busy_ms`: how long a
  // statement waits for another connection's lock before SQLITE_BUSY.
  static Result<Database> Open(const std::string& path, bool create, int busy_ms);
  Database() = default;
  ~Database();
  Database(Database&& other) noexcept;
  Database& operator=(Database&& other) noexcept;
  Database(const Database&) = delete;
  Database& operator=(const Database&) = delete;

  // Runs one or more statements without results (schema, pragmas).
  Status Exec(std::string_view sql);
  Result<Statement> Prepare(std::string_view sql);
  int64_t LastInsertId() const;
  int Changes() const;
  const std::string& path() const { return path_; }
  sqlite3* handle() const { return db_; }

  // The error of the last failed call on this connection, with `what` first.
  Status Error(std::string_view what, int code) const;

 private:
  sqlite3* db_ = nullptr;
  std::string path_;
};

class Statement {
 public:
  Statement() = default;
  ~Statement();
  Statement(Statement&& other) noexcept;
  Statement& operator=(Statement&& other) noexcept;
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  // Binds are 1-based, in the order of the statement's '?'s.
  Statement& Bind(int index, int64_t value);
  Statement& Bind(int index, double value);
  Statement& Bind(int index, std::string_view value);
  Statement& BindNull(int index);
  Statement& Bind(int index, const std::optional<int64_t>& value);

  // One step: true while a row is available, false when done.
  Result<bool> Step();
  // Steps to the end, for statements without results.
  Status Run();
  void Reset();

  int64_t Int(int column) const;
  double Real(int column) const;
  std::string Text(int column) const;
  bool IsNull(int column) const;

 private:
  friend class Database;
  Statement(const Database* db, sqlite3_stmt* stmt, std::string sql)
      : db_(db), stmt_(stmt), sql_(std::move(sql)) {}
  const Database* db_ = nullptr;
  sqlite3_stmt* stmt_ = nullptr;
  std::string sql_;
  int bind_error_ = SQLITE_OK;  // the first failed bind, reported by Step()
};

// BEGIN IMMEDIATE ... COMMIT; rolled back when destroyed uncommitted.
class Transaction {
 public:
  static Result<Transaction> Begin(Database& db);
  ~Transaction();
  Transaction(Transaction&& other) noexcept;
  Transaction& operator=(Transaction&&) = delete;
  Transaction(const Transaction&) = delete;
  Status Commit();

 private:
  explicit Transaction(Database* db) : db_(db) {}
  Database* db_ = nullptr;
};

}  // namespace hilumi::coordinator::sql

#endif  // HILUMI_COORDINATOR_SRC_SQLITE_H_
