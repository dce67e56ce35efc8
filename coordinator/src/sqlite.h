// A thin RAII layer over SQLite's C API for the ledger: one connection,
// prepared statements with positional binds, transactions, and every SQLite
// error turned into a Status that names the statement and SQLite's message.
// Not thread-safe: the ledger serialises its callers.
#ifndef HILUMI_COORDINATOR_SRC_SQLITE_H_
#define HILUMI_COORDINATOR_SRC_SQLITE_H_

#include <sqlite3.h>

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <utility>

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

// A prepared statement borrowed from a StatementCache: the same interface,
// and reset (bindings cleared) when it goes out of scope, so a half-read
// result never keeps a read open past its use.
class Borrowed {
 public:
  explicit Borrowed(Statement* s) : s_(s) {}
  ~Borrowed() {
    if (s_ != nullptr) s_->Reset();
  }
  Borrowed(Borrowed&& other) noexcept : s_(std::exchange(other.s_, nullptr)) {}
  Borrowed& operator=(Borrowed&&) = delete;
  Borrowed(const Borrowed&) = delete;

  template <typename T>
  Borrowed& Bind(int index, const T& value) {
    s_->Bind(index, value);
    return *this;
  }
  Borrowed& BindNull(int index) {
    s_->BindNull(index);
    return *this;
  }
  Result<bool> Step() { return s_->Step(); }
  Status Run() { return s_->Run(); }
  void Reset() { s_->Reset(); }
  int64_t Int(int column) const { return s_->Int(column); }
  double Real(int column) const { return s_->Real(column); }
  std::string Text(int column) const { return s_->Text(column); }
  bool IsNull(int column) const { return s_->IsNull(column); }

 private:
  Statement* s_;
};

// Prepares each distinct SQL text once per connection. A statement must not
// be borrowed again while it is still borrowed (no nesting of the same text).
class StatementCache {
 public:
  explicit StatementCache(Database* db) : db_(db) {}
  Result<Borrowed> Get(std::string_view sql);

 private:
  Database* db_;
  std::map<std::string, Statement, std::less<>> statements_;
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
