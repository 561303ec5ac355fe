#include "ecs_bridge/netft_box.hpp"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <map>
#include <sstream>
#include <algorithm>
#include <chrono>
#include <thread>

#include <Poco/AutoPtr.h>
#include <Poco/DOM/DOMParser.h>
#include <Poco/DOM/Document.h>
#include <Poco/DOM/Element.h>
#include <Poco/DOM/NodeList.h>
#include <Poco/Exception.h>
#include <Poco/Net/HTTPClientSession.h>
#include <Poco/Net/HTTPRequest.h>
#include <Poco/Net/HTTPResponse.h>
#include <Poco/SAX/SAXException.h>
#include <Poco/StreamCopier.h>
#include <Poco/Timespan.h>

namespace ecs_bridge::netft {
namespace {

constexpr const char* kPage = "/netftapi2.xml";

std::string Trim(const std::string& s) {
  const auto first = s.find_first_not_of(" \t\r\n");
  if (first == std::string::npos) return "";
  return s.substr(first, s.find_last_not_of(" \t\r\n") - first + 1);
}

std::string Tag(Poco::XML::Document& doc, const std::string& tag) {
  Poco::AutoPtr<Poco::XML::NodeList> nodes = doc.getElementsByTagName(tag);
  if (nodes->length() == 0) throw BoxError("NetFT configuration page has no <" + tag + ">");
  if (nodes->length() > 1) throw BoxError("NetFT configuration page has <" + tag + "> more than once");
  return Trim(nodes->item(0)->innerText());
}

double Count(Poco::XML::Document& doc, const std::string& tag) {
  const std::string text = Tag(doc, tag);
  errno = 0;
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (text.empty() || *end != '\0' || errno == ERANGE || !std::isfinite(v) || v <= 0) {
    throw BoxError("NetFT configuration page: <" + tag + "> is '" + text + "', expected a finite positive count");
  }
  return v;
}

bool Agree(double a, double b) { return std::abs(a - b) <= 1e-9 * std::max(std::abs(a), std::abs(b)); }

std::string Number(double v) {
  std::ostringstream out;
  out.precision(17);
  out << v;
  return out.str();
}

}  // namespace

std::optional<double> NewtonsPer(const std::string& unit) {
  static const std::map<std::string, double> kUnits{{"N", 1.0},       {"lbf", 4.4482216152605},
                                                    {"klbf", 4448.2216152605}, {"kN", 1000.0},
                                                    {"kgf", 9.80665}, {"gf", 0.00980665}};
  const auto it = kUnits.find(unit);
  return it == kUnits.end() ? std::nullopt : std::optional<double>(it->second);
}

std::optional<double> NewtonMetresPer(const std::string& unit) {
  static const std::map<std::string, double> kUnits{
      {"N-m", 1.0},   {"Nm", 1.0},          {"N-mm", 1e-3},      {"Nmm", 1e-3},      {"kN-m", 1000.0},
      {"lbf-in", 0.1129848290276167}, {"lbf-ft", 1.3558179483314004}, {"kgf-cm", 0.0980665}, {"kg-cm", 0.0980665}};
  const auto it = kUnits.find(unit);
  return it == kUnits.end() ? std::nullopt : std::optional<double>(it->second);
}

BoxCalibration ParseBoxConfiguration(const std::string& xml) {
  Poco::XML::DOMParser parser;
  Poco::AutoPtr<Poco::XML::Document> doc;
  try {
    doc = parser.parseString(xml);
  } catch (const Poco::Exception& e) {
    throw BoxError("NetFT configuration page is not XML: " + e.displayText());
  }
  BoxCalibration c;
  c.product_name = Tag(*doc, "prodname");
  c.counts_per_force_unit = Count(*doc, "cfgcpf");
  c.counts_per_torque_unit = Count(*doc, "cfgcpt");
  c.force_unit = Tag(*doc, "scfgfu");
  c.torque_unit = Tag(*doc, "scfgtu");
  const auto n = NewtonsPer(c.force_unit);
  if (!n) throw BoxError("NetFT configuration page: unknown force unit <scfgfu>" + c.force_unit + "</scfgfu>");
  const auto nm = NewtonMetresPer(c.torque_unit);
  if (!nm) throw BoxError("NetFT configuration page: unknown torque unit <scfgtu>" + c.torque_unit + "</scfgtu>");
  c.counts_per_n = c.counts_per_force_unit / *n;
  c.counts_per_nm = c.counts_per_torque_unit / *nm;
  return c;
}

std::string FetchBoxConfiguration(const std::string& host, int port, double timeout_s) {
  const std::string where = "http://" + host + ":" + std::to_string(port) + kPage;
  try {
    Poco::Net::HTTPClientSession session(host, static_cast<Poco::UInt16>(port));
    session.setTimeout(Poco::Timespan(static_cast<long>(timeout_s * 1e6)));
    Poco::Net::HTTPRequest request(Poco::Net::HTTPRequest::HTTP_GET, kPage, Poco::Net::HTTPMessage::HTTP_1_1);
    session.sendRequest(request);
    Poco::Net::HTTPResponse response;
    std::istream& body = session.receiveResponse(response);
    if (response.getStatus() != Poco::Net::HTTPResponse::HTTP_OK) {
      throw BoxError(where + ": HTTP " + std::to_string(response.getStatus()) + " " + response.getReason());
    }
    std::string text;
    Poco::StreamCopier::copyToString(body, text);
    return text;
  } catch (const Poco::Exception& e) {
    throw BoxUnreachable(where + ": " + e.displayText());
  }
}

CountsPerUnit ResolveCalibration(const std::optional<BoxCalibration>& box, const std::string& box_error,
                                 const std::optional<double>& counts_per_force,
                                 const std::optional<double>& counts_per_torque) {
  const bool overridden = counts_per_force.has_value() && counts_per_torque.has_value();
  if (box) {
    if (overridden && !Agree(*counts_per_force, box->counts_per_n)) {
      throw BoxError("bridge.netft.counts_per_force = " + Number(*counts_per_force) + " in the config, but the box (" +
                     box->product_name + ") reports " + Number(box->counts_per_n) + " counts per N (" +
                     Number(box->counts_per_force_unit) + " per " + box->force_unit +
                     "): drop the override or make it the box's");
    }
    if (overridden && !Agree(*counts_per_torque, box->counts_per_nm)) {
      throw BoxError("bridge.netft.counts_per_torque = " + Number(*counts_per_torque) + " in the config, but the box (" +
                     box->product_name + ") reports " + Number(box->counts_per_nm) + " counts per N*m (" +
                     Number(box->counts_per_torque_unit) + " per " + box->torque_unit +
                     "): drop the override or make it the box's");
    }
    return {box->counts_per_n, box->counts_per_nm, "the box (" + box->product_name + ")"};
  }
  if (overridden) {
    return {*counts_per_force, *counts_per_torque, "the config's override (the box's page: " + box_error + ")"};
  }
  throw BoxError("no NetFT calibration: " + box_error +
                 " (set bridge.netft.counts_per_force and counts_per_torque for a box without the page)");
}

std::optional<BoxCalibration> ReadBoxCalibration(const std::string& host, int port, double timeout_s,
                                                 const std::function<double()>& now_s, std::string* error) {
  const double deadline = now_s() + timeout_s;
  while (true) {
    std::string page;
    try {
      page = FetchBoxConfiguration(host, port, std::min(1.0, timeout_s));
    } catch (const BoxUnreachable& e) {
      *error = e.what();
      if (now_s() >= deadline) return std::nullopt;
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
      continue;
    } catch (const BoxError& e) {
      *error = e.what();
      return std::nullopt;
    }
    try {
      return ParseBoxConfiguration(page);
    } catch (const BoxError& e) {
      *error = e.what();
      return std::nullopt;
    }
  }
}

}  // namespace ecs_bridge::netft
